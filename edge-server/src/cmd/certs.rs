//! `a2uav-edge certs`: the fleet CA and per-UAV certificates.

use std::path::PathBuf;

use clap::Subcommand;

#[derive(Subcommand, Debug)]
pub(crate) enum CertsCommand {
    /// Create the fleet CA (ca.pem, ca.key) and the edge's certificate in DIR.
    Init {
        #[arg(long, default_value = "certs")]
        dir: PathBuf,
        /// Validity in days.
        #[arg(long, default_value_t = 825)]
        days: i64,
    },
    /// Issue uav-N.pem/.key (or edge.pem/.key with `edge`) signed by the CA in DIR.
    Issue {
        /// A UAV id, or `edge`.
        who: String,
        #[arg(long, default_value = "certs")]
        dir: PathBuf,
        /// Validity in days (negative: already expired, for testing refusals).
        #[arg(long, default_value_t = 825, allow_hyphen_values = true)]
        days: i64,
    },
    /// Revoke the current certificate of a UAV (or `edge`): adds it to the
    /// CA's revocation list DIR/crl.pem. Copy crl.pem to every node and
    /// restart it; nodes then refuse that certificate. `issue` gives a
    /// replacement.
    Revoke {
        /// A UAV id, or `edge`.
        who: String,
        #[arg(long, default_value = "certs")]
        dir: PathBuf,
    },
}

fn identity(who: &str) -> anyhow::Result<a2uav_common::wire::pki::Identity> {
    use a2uav_common::wire::pki::Identity;
    Ok(match who {
        "edge" => Identity::Edge,
        n => Identity::Uav(
            n.parse()
                .map_err(|_| anyhow::anyhow!("expected a UAV id or `edge`, got {n:?}"))?,
        ),
    })
}

pub(crate) fn certs_command(c: CertsCommand) -> anyhow::Result<()> {
    use a2uav_common::wire::pki::{Identity, certs};
    let written = match c {
        CertsCommand::Init { dir, days } => {
            anyhow::ensure!(days > 0, "--days: expected a positive number of days");
            let mut w = certs::init(&dir, days)?;
            w.extend(certs::issue(&dir, Identity::Edge, days)?);
            w
        }
        CertsCommand::Issue { who, dir, days } => certs::issue(&dir, identity(&who)?, days)?,
        CertsCommand::Revoke { who, dir } => vec![certs::revoke(&dir, identity(&who)?)?],
    };
    for p in written {
        println!("wrote {}", p.display());
    }
    Ok(())
}
