//! Machine-readable events on standard output, one JSON object per line.
//!
//! Logs go to standard error through `tracing`; standard output carries only
//! these events (`listening`, `generation_done`, `stats`, …), so operators and
//! the end-to-end tests can follow an agent without parsing log text.

use std::io::Write;
use std::sync::{Arc, PoisonError, RwLock};

use serde_json::Value;

/// Something that also receives every event (the edge's mission record).
pub type Sink = Arc<dyn Fn(&str, &Value) + Send + Sync>;

static SINK: RwLock<Option<Sink>> = RwLock::new(None);

/// Every later [`emit`] also goes to `sink` (`None`: stdout only).
pub fn set_sink(sink: Option<Sink>) {
    *SINK.write().unwrap_or_else(PoisonError::into_inner) = sink;
}

static LISTENERS: RwLock<Vec<(u64, Sink)>> = RwLock::new(Vec::new());
static NEXT_LISTENER: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);

/// A listener added by [`listen`]; it hears events until this is dropped.
#[derive(Debug)]
pub struct Listening(u64);

impl Drop for Listening {
    fn drop(&mut self) {
        LISTENERS
            .write()
            .unwrap_or_else(PoisonError::into_inner)
            .retain(|(id, _)| *id != self.0);
    }
}

/// Every later [`emit`] also goes to `listener`, synchronously and in
/// order, until the returned guard is dropped (the edge's dashboard). A
/// listener must be quick: it runs on the emitting thread.
pub fn listen(listener: Sink) -> Listening {
    let id = NEXT_LISTENER.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    LISTENERS
        .write()
        .unwrap_or_else(PoisonError::into_inner)
        .push((id, listener));
    Listening(id)
}

/// How many times each event name has been emitted by this process.
static COUNTS: std::sync::Mutex<std::collections::BTreeMap<String, u64>> =
    std::sync::Mutex::new(std::collections::BTreeMap::new());

/// Events emitted so far, by name (the edge's `a2uav_events_total`: plans,
/// repairs, losses, level changes). The names are the literals of the
/// `emit` calls, so the map stays small.
pub fn counts() -> std::collections::BTreeMap<String, u64> {
    COUNTS
        .lock()
        .unwrap_or_else(PoisonError::into_inner)
        .clone()
}

/// Writes `{"event": name, ...fields}` as one line and flushes.
pub fn emit(name: &str, fields: Value) {
    *COUNTS
        .lock()
        .unwrap_or_else(PoisonError::into_inner)
        .entry(name.to_owned())
        .or_default() += 1;
    let sink = SINK.read().unwrap_or_else(PoisonError::into_inner).clone();
    if let Some(sink) = sink {
        sink(name, &fields);
    }
    let listeners: Vec<Sink> = LISTENERS
        .read()
        .unwrap_or_else(PoisonError::into_inner)
        .iter()
        .map(|(_, l)| l.clone())
        .collect();
    for l in listeners {
        l(name, &fields);
    }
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

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::Mutex;

    #[test]
    fn a_listener_hears_events_until_its_guard_is_dropped() {
        let heard = Arc::new(Mutex::new(Vec::new()));
        let h = heard.clone();
        let guard = listen(Arc::new(move |name: &str, fields: &Value| {
            if name.starts_with("listener_test") {
                h.lock().unwrap().push((name.to_string(), fields.clone()));
            }
        }));
        emit("listener_test_a", serde_json::json!({ "n": 1 }));
        drop(guard);
        emit("listener_test_b", serde_json::json!({ "n": 2 }));
        let heard = heard.lock().unwrap().clone();
        assert_eq!(
            heard,
            vec![("listener_test_a".to_string(), serde_json::json!({ "n": 1 }))]
        );
    }

    #[test]
    fn every_emit_is_counted_by_name() {
        let before = counts().get("counted_test_event").copied().unwrap_or(0);
        emit("counted_test_event", serde_json::json!({}));
        emit("counted_test_event", serde_json::json!({ "n": 2 }));
        assert_eq!(counts()["counted_test_event"], before + 2);
        assert!(!counts().contains_key("never_emitted_test_event"));
    }
}
