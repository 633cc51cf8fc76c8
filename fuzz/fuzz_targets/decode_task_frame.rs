//! Feeds arbitrary bytes to the task-frame decoder. It must never panic,
//! never accept a frame larger than the limits, and every frame it accepts
//! must re-encode to the same bytes.
#![no_main]

use a2uav_common::wire::uav_to_edge::{Limits, check, decode, encode};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let limits = Limits {
        max_payload: 1 << 16,
        max_scenario: 64,
    };
    if let Ok(len) = check(data, &limits) {
        assert!(len <= data.len());
        if let Ok(task) = decode(data, &limits) {
            assert!(task.payload.len() <= limits.max_payload);
            assert_eq!(encode(&task), &data[..len]);
        }
    }
});
