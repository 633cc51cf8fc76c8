//! Task frames sent from a UAV toward the edge server σ (and relayed
//! unchanged by every UAV on the path).
//!
//! A frame is the bincode-1.3 encoding (fixed-width little-endian integers,
//! `u64` length prefixes, a one-byte `Option` tag) of:
//!
//! | field          | type          | notes                                   |
//! |----------------|---------------|-----------------------------------------|
//! | `magic`        | `u32`         | `0x5455_3241`, bytes `A2UT`             |
//! | `version`      | `u16`         | [`VERSION`]                             |
//! | `task_id`      | `u64`         | unique per origin UAV                   |
//! | `origin_uav`   | `u32`         | the UAV that created the task           |
//! | `target_id`    | `u32`         | the target it watches                   |
//! | `level`        | `u8`          | compression level 1..=100               |
//! | `created_us`   | `u64`         | creation time, µs since the Unix epoch  |
//! | `scenario`     | `String`      | at most [`Limits::max_scenario`] bytes  |
//! | `ground_truth` | `Option<u16>` | class index, for dataset replay         |
//! | `payload`      | `Vec<u8>`     | the JPEG; length checked before reading |
//!
//! The brief asks for bincode's wire format. The `bincode` crate itself is
//! not an option (3.0.0 is a deliberate compile error, 1.3 and 2.0 are
//! unmaintained, RUSTSEC-2025-0141), so the encoding is done by `wincode`,
//! which is maintained, produces bincode-1.3 bytes and refuses to preallocate
//! beyond a limit. Framing is the mini-redis pattern: [`check`] walks the
//! lengths of a buffered prefix and answers [`FrameError::Incomplete`] until a
//! whole frame is there, rejecting any length over [`Limits`] before a byte of
//! it is allocated; [`decode`] then parses the checked frame.

use thiserror::Error;
use wincode::{SchemaRead, SchemaWrite};

use crate::planning::level::CompressionLevel;

/// `b"A2UT"` read as a little-endian `u32`.
pub const MAGIC: u32 = u32::from_le_bytes(*b"A2UT");
/// The frame layout version this build speaks.
pub const VERSION: u16 = 1;
/// Bytes before the scenario string: magic, version, task id, origin, target,
/// level, creation time, and the scenario's length prefix.
const FIXED_PREFIX: usize = 4 + 2 + 8 + 4 + 4 + 1 + 8 + 8;

/// Size bounds enforced while a frame is being read.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Limits {
    /// Largest JPEG payload accepted, in bytes.
    pub max_payload: usize,
    /// Longest scenario name accepted, in bytes.
    pub max_scenario: usize,
}

impl Default for Limits {
    fn default() -> Self {
        Self {
            max_payload: 4 << 20,
            max_scenario: 64,
        }
    }
}

/// Everything about a task except its image.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct TaskHeader {
    pub task_id: u64,
    pub origin_uav: u32,
    pub target_id: u32,
    pub level: CompressionLevel,
    pub created_us: u64,
    pub scenario: String,
    pub ground_truth: Option<u16>,
}

/// A task: header and JPEG bytes.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Task {
    pub header: TaskHeader,
    pub payload: Vec<u8>,
}

/// Why a buffer is not (yet) a valid frame.
#[derive(Debug, Error, PartialEq, Eq)]
pub enum FrameError {
    /// More bytes are needed; `needed` is a lower bound on the total frame size.
    #[error("incomplete frame: need at least {needed} bytes")]
    Incomplete { needed: usize },
    #[error("bad magic {found:#010x} (expected {MAGIC:#010x} \"A2UT\"): not an A²-UAV task stream")]
    BadMagic { found: u32 },
    #[error("unsupported protocol version {found} (this build speaks {VERSION})")]
    UnsupportedVersion { found: u16 },
    #[error("scenario name of {len} bytes exceeds the limit of {max}")]
    ScenarioTooLong { len: u64, max: usize },
    #[error("payload of {len} bytes exceeds the limit of {max}")]
    PayloadTooLarge { len: u64, max: usize },
    #[error("invalid Option tag {0} for ground_truth (expected 0 or 1)")]
    BadOptionTag(u8),
    #[error("compression level {0} outside 1..=100")]
    BadLevel(u8),
    #[error("scenario name is not UTF-8")]
    ScenarioNotUtf8,
    #[error("empty payload: a task must carry an image")]
    EmptyPayload,
    #[error("malformed frame: {0}")]
    Malformed(String),
}

#[derive(SchemaWrite, SchemaRead)]
struct WireFrame {
    magic: u32,
    version: u16,
    task_id: u64,
    origin_uav: u32,
    target_id: u32,
    level: u8,
    created_us: u64,
    scenario: String,
    ground_truth: Option<u16>,
    payload: Vec<u8>,
}

fn u16_at(b: &[u8], at: usize) -> u16 {
    u16::from_le_bytes([b[at], b[at + 1]])
}
fn u32_at(b: &[u8], at: usize) -> u32 {
    u32::from_le_bytes([b[at], b[at + 1], b[at + 2], b[at + 3]])
}
fn u64_at(b: &[u8], at: usize) -> u64 {
    let mut a = [0u8; 8];
    a.copy_from_slice(&b[at..at + 8]);
    u64::from_le_bytes(a)
}

/// Checks that `buf` starts with a complete, well-bounded frame and returns
/// its length in bytes. Allocates nothing.
///
/// Errors other than [`FrameError::Incomplete`] mean the stream is corrupt
/// and the connection should be closed.
pub fn check(buf: &[u8], limits: &Limits) -> Result<usize, FrameError> {
    let need = |n: usize| FrameError::Incomplete { needed: n };
    if buf.len() < 6 {
        // Reject a wrong magic as soon as its four bytes are in.
        if buf.len() >= 4 && u32_at(buf, 0) != MAGIC {
            return Err(FrameError::BadMagic {
                found: u32_at(buf, 0),
            });
        }
        return Err(need(FIXED_PREFIX));
    }
    let magic = u32_at(buf, 0);
    if magic != MAGIC {
        return Err(FrameError::BadMagic { found: magic });
    }
    let version = u16_at(buf, 4);
    if version != VERSION {
        return Err(FrameError::UnsupportedVersion { found: version });
    }
    if buf.len() < FIXED_PREFIX {
        return Err(need(FIXED_PREFIX));
    }
    let level = buf[22];
    if !(1..=100).contains(&level) {
        return Err(FrameError::BadLevel(level));
    }
    let scen_len = u64_at(buf, FIXED_PREFIX - 8);
    if scen_len > limits.max_scenario as u64 {
        return Err(FrameError::ScenarioTooLong {
            len: scen_len,
            max: limits.max_scenario,
        });
    }
    let mut at = FIXED_PREFIX + scen_len as usize;
    // Option tag.
    if buf.len() < at + 1 {
        return Err(need(at + 1 + 8));
    }
    at += match buf[at] {
        0 => 1,
        1 => 3,
        t => return Err(FrameError::BadOptionTag(t)),
    };
    if buf.len() < at + 8 {
        return Err(need(at + 8));
    }
    let payload_len = u64_at(buf, at);
    if payload_len > limits.max_payload as u64 {
        return Err(FrameError::PayloadTooLarge {
            len: payload_len,
            max: limits.max_payload,
        });
    }
    if payload_len == 0 {
        return Err(FrameError::EmptyPayload);
    }
    let total = at + 8 + payload_len as usize;
    if buf.len() < total {
        return Err(need(total));
    }
    Ok(total)
}

/// Encodes a task as one frame.
pub fn encode(task: &Task) -> Vec<u8> {
    let h = &task.header;
    let wire = WireFrame {
        magic: MAGIC,
        version: VERSION,
        task_id: h.task_id,
        origin_uav: h.origin_uav,
        target_id: h.target_id,
        level: h.level.get(),
        created_us: h.created_us,
        scenario: h.scenario.clone(),
        ground_truth: h.ground_truth,
        payload: task.payload.clone(),
    };
    // Serializing plain integers, a String and a Vec into a Vec cannot fail.
    wincode::serialize(&wire).unwrap_or_else(|e| unreachable!("wincode encode: {e}"))
}

/// Decodes one frame that [`check`] accepted (it re-checks, so any slice is safe).
pub fn decode(frame: &[u8], limits: &Limits) -> Result<Task, FrameError> {
    let len = check(frame, limits)?;
    let frame = &frame[..len];
    let wire: WireFrame = wincode::deserialize(frame).map_err(|e| {
        let msg = e.to_string();
        if msg.contains("utf") || msg.contains("UTF") {
            FrameError::ScenarioNotUtf8
        } else {
            FrameError::Malformed(msg)
        }
    })?;
    let level =
        CompressionLevel::try_from(wire.level).map_err(|_| FrameError::BadLevel(wire.level))?;
    Ok(Task {
        header: TaskHeader {
            task_id: wire.task_id,
            origin_uav: wire.origin_uav,
            target_id: wire.target_id,
            level,
            created_us: wire.created_us,
            scenario: wire.scenario,
            ground_truth: wire.ground_truth,
        },
        payload: wire.payload,
    })
}

/// Reads the fields a relay needs (origin, task id, creation time) from a
/// checked frame without copying the payload.
pub fn peek_route(frame: &[u8]) -> Option<(u32, u64, u64)> {
    (frame.len() >= FIXED_PREFIX).then(|| (u32_at(frame, 14), u64_at(frame, 6), u64_at(frame, 23)))
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn sample() -> Task {
        Task {
            header: TaskHeader {
                task_id: 7,
                origin_uav: 3,
                target_id: 2,
                level: CompressionLevel::new(50).unwrap(),
                created_us: 1_700_000_000_000_001,
                scenario: "maritime".into(),
                ground_truth: Some(554),
            },
            payload: vec![0xFF, 0xD8, 0xFF, 0xD9],
        }
    }

    /// The bytes of `sample()`, written out by hand from the layout table.
    /// If this test fails, the wire format changed: bump VERSION.
    const GOLDEN: &[u8] = &[
        0x41, 0x32, 0x55, 0x54, // magic "A2UT"
        0x01, 0x00, // version 1
        7, 0, 0, 0, 0, 0, 0, 0, // task_id
        3, 0, 0, 0, // origin_uav
        2, 0, 0, 0,  // target_id
        50, // level
        0x01, 0x40, 0x1e, 0x18, 0x24, 0x0a, 0x06, 0x00, // created_us
        8, 0, 0, 0, 0, 0, 0, 0, b'm', b'a', b'r', b'i', b't', b'i', b'm', b'e', // scenario
        1, 0x2a, 0x02, // Some(554)
        4, 0, 0, 0, 0, 0, 0, 0, 0xFF, 0xD8, 0xFF, 0xD9, // payload
    ];

    #[test]
    fn golden_bytes() {
        assert_eq!(encode(&sample()), GOLDEN);
        assert_eq!(decode(GOLDEN, &Limits::default()), Ok(sample()));
        assert_eq!(peek_route(GOLDEN), Some((3, 7, 1_700_000_000_000_001)));
    }

    #[test]
    fn golden_bytes_without_ground_truth() {
        let mut t = sample();
        t.header.ground_truth = None;
        let bytes = encode(&t);
        assert_eq!(bytes.len(), GOLDEN.len() - 2);
        assert_eq!(bytes[47], 0);
        assert_eq!(decode(&bytes, &Limits::default()), Ok(t));
    }

    #[test]
    fn every_prefix_is_incomplete() {
        for n in 0..GOLDEN.len() {
            match check(&GOLDEN[..n], &Limits::default()) {
                Err(FrameError::Incomplete { needed }) => assert!(needed > n, "prefix {n}"),
                other => panic!("prefix {n}: {other:?}"),
            }
        }
    }

    #[test]
    fn oversized_payload_rejected_before_reading_it() {
        let limits = Limits {
            max_payload: 3,
            ..Limits::default()
        };
        // Only the header is present: the length alone must be enough to refuse.
        let head = &GOLDEN[..GOLDEN.len() - 4];
        assert_eq!(
            check(head, &limits),
            Err(FrameError::PayloadTooLarge { len: 4, max: 3 })
        );
        let mut huge = head[..head.len() - 8].to_vec();
        huge.extend_from_slice(&u64::MAX.to_le_bytes());
        assert!(matches!(
            check(&huge, &Limits::default()),
            Err(FrameError::PayloadTooLarge { .. })
        ));
    }

    #[test]
    fn bad_magic_version_level_tag() {
        let mut b = GOLDEN.to_vec();
        b[0] = b'X';
        assert!(matches!(
            check(&b[..4], &Limits::default()),
            Err(FrameError::BadMagic { .. })
        ));
        let mut b = GOLDEN.to_vec();
        b[4] = 9;
        assert_eq!(
            check(&b, &Limits::default()),
            Err(FrameError::UnsupportedVersion { found: 9 })
        );
        let mut b = GOLDEN.to_vec();
        b[22] = 0;
        assert_eq!(check(&b, &Limits::default()), Err(FrameError::BadLevel(0)));
        let mut b = GOLDEN.to_vec();
        b[47] = 2;
        assert_eq!(
            check(&b, &Limits::default()),
            Err(FrameError::BadOptionTag(2))
        );
    }

    #[test]
    fn scenario_limits_and_utf8() {
        let limits = Limits {
            max_scenario: 4,
            ..Limits::default()
        };
        assert_eq!(
            check(GOLDEN, &limits),
            Err(FrameError::ScenarioTooLong { len: 8, max: 4 })
        );
        let mut b = GOLDEN.to_vec();
        b[40] = 0xFF;
        assert_eq!(
            decode(&b, &Limits::default()),
            Err(FrameError::ScenarioNotUtf8)
        );
    }

    #[test]
    fn empty_payload_rejected() {
        let mut t = sample();
        t.payload.clear();
        assert_eq!(
            check(&encode(&t), &Limits::default()),
            Err(FrameError::EmptyPayload)
        );
    }

    fn arb_task() -> impl Strategy<Value = Task> {
        (
            any::<u64>(),
            any::<u32>(),
            any::<u32>(),
            1u32..=100,
            any::<u64>(),
            "[a-z_-]{0,64}",
            proptest::option::of(any::<u16>()),
            proptest::collection::vec(any::<u8>(), 1..2048),
        )
            .prop_map(
                |(task_id, origin_uav, target_id, l, created_us, scenario, gt, payload)| Task {
                    header: TaskHeader {
                        task_id,
                        origin_uav,
                        target_id,
                        level: CompressionLevel::new(l).unwrap(),
                        created_us,
                        scenario,
                        ground_truth: gt,
                    },
                    payload,
                },
            )
    }

    proptest! {
        #[test]
        fn round_trip(t in arb_task()) {
            let bytes = encode(&t);
            prop_assert_eq!(check(&bytes, &Limits::default()), Ok(bytes.len()));
            prop_assert_eq!(decode(&bytes, &Limits::default()), Ok(t));
        }

        #[test]
        fn frames_back_to_back(a in arb_task(), b in arb_task()) {
            let mut buf = encode(&a);
            let first = buf.len();
            buf.extend(encode(&b));
            prop_assert_eq!(check(&buf, &Limits::default()), Ok(first));
            prop_assert_eq!(decode(&buf[first..], &Limits::default()), Ok(b));
        }

        #[test]
        fn garbage_never_panics(bytes in proptest::collection::vec(any::<u8>(), 0..256)) {
            let _ = decode(&bytes, &Limits::default());
        }
    }
}
