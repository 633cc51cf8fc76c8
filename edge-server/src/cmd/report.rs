//! `report`: the report of a mission record, also of an edge that is still
//! running or was killed (the record is SQLite in WAL mode).

use std::path::Path;

/// Prints the record's report as a table, or everything as JSON.
pub(crate) fn report_command(db: &Path, json: bool) -> anyhow::Result<()> {
    let recorded = a2uav_edge::record::read(db)?;
    if json {
        println!("{}", serde_json::to_string_pretty(&recorded)?);
    } else {
        print!("{}", recorded.table());
    }
    Ok(())
}
