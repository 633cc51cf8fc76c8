//! Machine-readable events on standard output, one JSON object per line.
//!
//! Logs go to standard error through `tracing`; standard output carries only
//! these events (`listening`, `generation_done`, `stats`, …), so operators and
//! the end-to-end tests can follow an agent without parsing log text.

use std::io::Write;

use serde_json::Value;

/// Writes `{"event": name, ...fields}` as one line and flushes.
pub fn emit(name: &str, fields: Value) {
    let mut obj = serde_json::Map::new();
    obj.insert("event".into(), Value::from(name));
    if let Value::Object(m) = fields {
        obj.extend(m);
    }
    let line = Value::Object(obj).to_string();
    let mut out = std::io::stdout().lock();
    // A closed stdout must not take the daemon down.
    let _ = writeln!(out, "{line}");
    let _ = out.flush();
}
