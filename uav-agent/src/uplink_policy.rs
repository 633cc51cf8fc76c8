//! What an uplink sends next, and what its hop carries: the sans-IO core
//! shared by the TCP ([`crate::uplink`]) and QUIC ([`crate::uplink_quic`])
//! uplinks.
//!
//! Both transports used to keep a FIFO and check only whether the task at
//! its head had expired. The policy instead holds every task waiting at
//! this UAV, its own and its children's alike, and hands out the one whose
//! deadline comes first (earliest deadline first; ties by arrival). A task
//! is dropped instead of sent when
//! - its deadline Δ has passed (`expired`), or
//! - its remaining slack is below the time the hop is measured to need for
//!   its bytes (`hopeless`): sending it would spend airtime on a task that
//!   cannot arrive in time, at the cost of one that still can.
//!
//! Bytes the transport still holds ahead of the task (TCP: the socket's
//! send queue, unsent and unacknowledged, which a write's completion does
//! not wait for) count in the time the task needs ([`UplinkPolicy::next_behind`]):
//! measured on the testbed, leaving them out let tasks through that then
//! arrived after Δ behind a cut trunk (docs/closed-loop.md). Counting the
//! unacknowledged bytes in full is conservative by at most one window in
//! flight (some of them have arrived already). The QUIC uplink passes 0:
//! its send ends when the peer acknowledged the stream, and the streams it
//! keeps in flight at once are not counted.
//!
//! The hopeless rule needs a rate, so it never fires before the hop has
//! carried something within the last [`WINDOW_US`] (a rate from before
//! an idle spell is forgotten, as in the ns-3 senders), and it can be switched off (`hopeless_drop = false`)
//! to measure what it is worth. It judges this hop only: the hops after
//! this one are unknown here, so a task may still be late further up; the
//! rule drops nothing that could arrive on time.
//!
//! [`LinkMeter`] is the link measurement. A transport reports each task's
//! send as (bytes, start, end): for TCP the end is when the write completed
//! (the uplink sets `TCP_NOTSENT_LOWAT`, so the kernel then holds at most
//! 16 KiB unsent, besides what is in flight unacknowledged), for QUIC when
//! the peer acknowledged the whole stream. Queueing delay counts the tasks
//! that began sending only: tasks dropped `expired` or `hopeless` waited
//! longer, so under overload it reads low (the queue length does not). The rate is bytes over *busy*
//! time in a sliding window: the union of the send intervals, so an idle
//! link reads its capacity when last used, not the (lower) demand.
//!
//! Every function takes the time from its caller, in the µs of
//! [`a2uav_common::clock::now_us`], so the tests run in virtual time.

use std::cmp::Reverse;
use std::collections::{BinaryHeap, VecDeque};

use a2uav_common::planning::deadline::on_time;
use serde::{Deserialize, Serialize};

use crate::stats::DropReason;
use crate::uplink::QueuedTask;

/// How long the meter remembers sends (µs).
pub const WINDOW_US: u64 = 2_000_000;

/// What the policy says to do next.
#[derive(Debug)]
pub enum Next {
    /// Send this task.
    Send(QueuedTask),
    /// Count this task as dropped for `reason`.
    Drop(QueuedTask, DropReason),
    /// Nothing is waiting.
    Idle,
}

/// A task in the queue, ordered so that the heap's top is the earliest
/// deadline (ties: the earliest arrival).
#[derive(Debug)]
struct Waiting {
    deadline_us: u64,
    arrival: u64,
    enqueued_us: u64,
    task: QueuedTask,
}

impl Waiting {
    fn key(&self) -> Reverse<(u64, u64)> {
        Reverse((self.deadline_us, self.arrival))
    }
}

impl PartialEq for Waiting {
    fn eq(&self, other: &Self) -> bool {
        self.key() == other.key()
    }
}

impl Eq for Waiting {}

impl PartialOrd for Waiting {
    fn partial_cmp(&self, other: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(other))
    }
}

impl Ord for Waiting {
    fn cmp(&self, other: &Self) -> std::cmp::Ordering {
        self.key().cmp(&other.key())
    }
}

/// The uplink's queue and drop rules (see the module doc).
#[derive(Debug)]
pub struct UplinkPolicy {
    deadline_us: u64,
    capacity: usize,
    hopeless_drop: bool,
    queue: BinaryHeap<Waiting>,
    arrivals: u64,
    queued_bytes: u64,
    meter: LinkMeter,
}

impl UplinkPolicy {
    /// A policy holding at most `capacity` tasks (at least one) with
    /// deadline `deadline_us` after creation.
    pub fn new(deadline_us: u64, capacity: usize, hopeless_drop: bool) -> Self {
        Self {
            deadline_us,
            capacity: capacity.max(1),
            hopeless_drop,
            queue: BinaryHeap::new(),
            arrivals: 0,
            queued_bytes: 0,
            meter: LinkMeter::default(),
        }
    }

    /// Whether another task may be taken in. When full, the uplink leaves
    /// new tasks in the channel, so producers feel the back-pressure.
    pub fn has_room(&self) -> bool {
        self.queue.len() < self.capacity
    }

    pub fn len(&self) -> usize {
        self.queue.len()
    }

    pub fn is_empty(&self) -> bool {
        self.queue.is_empty()
    }

    /// Takes a task in at `now_us`.
    pub fn push(&mut self, task: QueuedTask, now_us: u64) {
        self.arrivals += 1;
        self.queued_bytes += task.frame.len() as u64;
        self.queue.push(Waiting {
            deadline_us: task.created_us.saturating_add(self.deadline_us),
            arrival: self.arrivals,
            enqueued_us: now_us,
            task,
        });
    }

    /// The next thing to do at `now_us`, with nothing ahead of it in the
    /// transport.
    pub fn next(&mut self, now_us: u64) -> Next {
        self.next_behind(now_us, 0)
    }

    /// The next thing to do at `now_us` when the transport still holds
    /// `ahead_bytes` that will go out before the task's: the hopeless rule
    /// counts them in the time the task needs.
    pub fn next_behind(&mut self, now_us: u64, ahead_bytes: u64) -> Next {
        let Some(w) = self.queue.pop() else {
            return Next::Idle;
        };
        self.queued_bytes -= w.task.frame.len() as u64;
        if !on_time(w.task.created_us, now_us, self.deadline_us) {
            return Next::Drop(w.task, DropReason::Expired);
        }
        if self.hopeless_drop {
            // Judge at the rate of the last window before now, not of the
            // last send (after an idle spell the window is empty: unknown),
            // as the ns-3 senders' meter does.
            self.meter.expire(now_us);
            let slack = w.deadline_us.saturating_sub(now_us);
            let bytes = w.task.frame.len().saturating_add(ahead_bytes as usize);
            if let Some(need) = self.meter.transfer_us(bytes) {
                if need > slack {
                    return Next::Drop(w.task, DropReason::Hopeless);
                }
            }
        }
        self.meter
            .queued(now_us.saturating_sub(w.enqueued_us), now_us);
        Next::Send(w.task)
    }

    /// Takes out the next task if its deadline has passed at `now_us`
    /// (while the hop is unreachable, so that dead tasks do not hold the
    /// queue's room).
    pub fn pop_expired(&mut self, now_us: u64) -> Option<QueuedTask> {
        let top = self.queue.peek()?;
        if on_time(top.task.created_us, now_us, self.deadline_us) {
            return None;
        }
        let w = self.queue.pop()?;
        self.queued_bytes -= w.task.frame.len() as u64;
        Some(w.task)
    }

    /// A send of `bytes` that began at `start_us` completed at `end_us`.
    pub fn sent(&mut self, bytes: usize, start_us: u64, end_us: u64) {
        self.meter.sent(bytes, start_us, end_us);
    }

    /// Takes everything still waiting (at shutdown, to count it).
    pub fn drain(&mut self) -> impl Iterator<Item = QueuedTask> + '_ {
        self.queued_bytes = 0;
        self.queue.drain().map(|w| w.task)
    }

    /// What the hop carries and what waits for it, at `now_us`.
    pub fn link(&mut self, now_us: u64) -> LinkStats {
        self.meter.expire(now_us);
        LinkStats {
            queued: self.queue.len() as u64,
            queued_bytes: self.queued_bytes,
            ..self.meter.stats()
        }
    }
}

/// The uplink's measurements, reported in the agent's stats and on
/// `/metrics`. `None`: nothing sent in the last [`WINDOW_US`].
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct LinkStats {
    /// Bytes the hop carried per second of busy time over the window.
    pub goodput_bytes_per_s: Option<f64>,
    /// Mean time a task waited at this UAV before its send began (ms).
    pub queueing_delay_ms: Option<f64>,
    /// Mean time from the start of a task's send to its end (ms).
    pub send_ms: Option<f64>,
    /// Tasks and bytes waiting now.
    pub queued: u64,
    pub queued_bytes: u64,
}

#[derive(Clone, Copy, Debug)]
struct Send {
    end_us: u64,
    bytes: u64,
    /// The part of this send's interval not covered by earlier sends.
    busy_us: u64,
    send_us: u64,
}

/// Sliding-window measurement of one hop (see the module doc).
#[derive(Debug, Default)]
pub struct LinkMeter {
    sends: VecDeque<Send>,
    /// (time, queueing delay) of tasks that began sending.
    waits: VecDeque<(u64, u64)>,
    /// End of the busy period so far: sends overlapping it add only
    /// their uncovered part.
    busy_until: u64,
    bytes: u64,
    busy_us: u64,
    send_us: u64,
    wait_us: u64,
}

impl LinkMeter {
    /// A send of `bytes` over `[start_us, end_us]`.
    pub fn sent(&mut self, bytes: usize, start_us: u64, end_us: u64) {
        let end_us = end_us.max(start_us);
        let from = start_us.max(self.busy_until);
        let busy_us = end_us.saturating_sub(from);
        self.busy_until = self.busy_until.max(end_us);
        let s = Send {
            end_us,
            bytes: bytes as u64,
            busy_us,
            send_us: end_us - start_us,
        };
        self.bytes += s.bytes;
        self.busy_us += s.busy_us;
        self.send_us += s.send_us;
        self.sends.push_back(s);
        self.expire(end_us);
    }

    /// A task that waited `wait_us` began sending at `now_us`.
    pub fn queued(&mut self, wait_us: u64, now_us: u64) {
        self.waits.push_back((now_us, wait_us));
        self.wait_us += wait_us;
        self.expire(now_us);
    }

    /// Forgets what is older than the window at `now_us`.
    pub fn expire(&mut self, now_us: u64) {
        let from = now_us.saturating_sub(WINDOW_US);
        while self.sends.front().is_some_and(|s| s.end_us < from) {
            let s = self.sends.pop_front().expect("front exists");
            self.bytes -= s.bytes;
            self.busy_us -= s.busy_us;
            self.send_us -= s.send_us;
        }
        while self.waits.front().is_some_and(|w| w.0 < from) {
            let (_, w) = self.waits.pop_front().expect("front exists");
            self.wait_us -= w;
        }
    }

    /// Bytes per busy second, once something was sent in the window.
    pub fn rate(&self) -> Option<f64> {
        // A window of instant sends (all within one µs) says nothing.
        (self.busy_us > 0).then(|| self.bytes as f64 * 1e6 / self.busy_us as f64)
    }

    /// How long `bytes` would take at the measured rate (µs).
    pub fn transfer_us(&self, bytes: usize) -> Option<u64> {
        self.rate().map(|r| (bytes as f64 * 1e6 / r).ceil() as u64)
    }

    fn stats(&self) -> LinkStats {
        let n = self.sends.len() as f64;
        LinkStats {
            goodput_bytes_per_s: self.rate(),
            queueing_delay_ms: (!self.waits.is_empty())
                .then(|| self.wait_us as f64 / 1e3 / self.waits.len() as f64),
            send_ms: (n > 0.0).then(|| self.send_us as f64 / 1e3 / n),
            queued: 0,
            queued_bytes: 0,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const DELTA: u64 = 100_000;

    fn task(origin: u32, created_us: u64, bytes: usize) -> QueuedTask {
        QueuedTask {
            frame: vec![0; bytes],
            created_us,
            origin,
        }
    }

    fn sends(p: &mut UplinkPolicy, now: u64) -> Vec<(u32, Option<DropReason>)> {
        let mut out = Vec::new();
        loop {
            match p.next(now) {
                Next::Send(t) => out.push((t.origin, None)),
                Next::Drop(t, r) => out.push((t.origin, Some(r))),
                Next::Idle => return out,
            }
        }
    }

    #[test]
    fn the_earliest_deadline_goes_first_whoever_made_it() {
        let mut p = UplinkPolicy::new(DELTA, 8, true);
        // Own fresh task first, then an older child's, then a tie.
        p.push(task(1, 50_000, 10), 60_000);
        p.push(task(2, 20_000, 10), 60_000);
        p.push(task(3, 50_000, 10), 60_000);
        assert_eq!(sends(&mut p, 60_000), vec![(2, None), (1, None), (3, None)]);
    }

    #[test]
    fn an_expired_task_is_dropped_and_the_boundary_is_still_on_time() {
        let mut p = UplinkPolicy::new(DELTA, 8, true);
        p.push(task(1, 0, 10), 0);
        p.push(task(2, 1, 10), 0);
        // At exactly Δ after task 2's creation task 1 is 1 µs late.
        assert_eq!(
            sends(&mut p, DELTA + 1),
            vec![(1, Some(DropReason::Expired)), (2, None)]
        );
    }

    #[test]
    fn bytes_still_in_the_transport_count_in_the_time_a_task_needs() {
        let mut p = UplinkPolicy::new(DELTA, 8, true);
        // 1 MB/s; a 50 kB task with 100 ms of slack: 50 ms alone.
        p.sent(100_000, 0, 100_000);
        p.push(task(1, 100_000, 50_000), 100_000);
        match p.next_behind(100_000, 40_000) {
            Next::Send(t) => assert_eq!(t.origin, 1, "90 ms fit in 100"),
            other => panic!("{other:?}"),
        }
        // Behind 60 kB still queued in the socket it needs 110 ms.
        p.push(task(2, 100_000, 50_000), 100_000);
        match p.next_behind(100_000, 60_000) {
            Next::Drop(t, DropReason::Hopeless) => assert_eq!(t.origin, 2),
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn a_task_that_cannot_make_it_at_the_measured_rate_is_hopeless() {
        let mut p = UplinkPolicy::new(DELTA, 8, true);
        // Unmeasured: nothing is hopeless, however big.
        p.push(task(1, 0, 10_000_000), 0);
        assert_eq!(sends(&mut p, 0), vec![(1, None)]);
        // The hop carried 100 kB in 100 ms: 1 MB/s.
        p.sent(100_000, 0, 100_000);
        assert_eq!(p.meter.rate(), Some(1e6));
        // 50 kB needs 50 ms. Created at 100 ms: 100 ms of slack at 100 ms,
        // 40 ms at 160 ms.
        p.push(task(2, 100_000, 50_000), 100_000);
        assert_eq!(sends(&mut p, 100_000), vec![(2, None)]);
        p.push(task(3, 100_000, 50_000), 100_000);
        assert_eq!(
            sends(&mut p, 160_000),
            vec![(3, Some(DropReason::Hopeless))]
        );
        // Switched off, the same task is sent.
        let mut off = UplinkPolicy::new(DELTA, 8, false);
        off.sent(100_000, 0, 100_000);
        off.push(task(3, 100_000, 50_000), 100_000);
        assert_eq!(sends(&mut off, 160_000), vec![(3, None)]);
    }

    #[test]
    fn a_rate_older_than_the_window_judges_nothing() {
        let mut p = UplinkPolicy::new(DELTA, 8, true);
        // 1 MB/s measured over [0, 100 ms]; a 500 kB task would need 500 ms
        // of its 100 ms slack at that rate.
        p.sent(100_000, 0, 100_000);
        p.push(task(1, 150_000, 500_000), 150_000);
        assert_eq!(
            sends(&mut p, 150_000),
            vec![(1, Some(DropReason::Hopeless))]
        );
        // Three seconds later that measurement is out of the window: the
        // rate is unknown and the same task is sent.
        let later = 100_000 + WINDOW_US + 1_000_000;
        p.push(task(2, later, 500_000), later);
        assert_eq!(sends(&mut p, later), vec![(2, None)]);
    }

    #[test]
    fn the_rate_counts_busy_time_only_and_overlaps_once() {
        let mut m = LinkMeter::default();
        // Two 100 kB sends of 100 ms each, 400 ms apart: the idle gap does
        // not lower the rate.
        m.sent(100_000, 0, 100_000);
        m.sent(100_000, 500_000, 600_000);
        assert_eq!(m.rate(), Some(1e6));
        // Two overlapping streams (QUIC) over one 100 ms interval carried
        // 200 kB: 2 MB/s, not 1.
        let mut q = LinkMeter::default();
        q.sent(100_000, 0, 100_000);
        q.sent(100_000, 0, 100_000);
        assert_eq!(q.rate(), Some(2e6));
        // Sends that took no time say nothing about the rate.
        let mut z = LinkMeter::default();
        z.sent(10, 5, 5);
        assert_eq!(z.rate(), None);
    }

    #[test]
    fn the_window_forgets_old_sends_so_a_cut_shows_within_it() {
        let mut p = UplinkPolicy::new(DELTA, 8, true);
        // 2.5 MB/s for a second, then 0.6 MB/s.
        for i in 0..10 {
            p.sent(250_000, i * 100_000, i * 100_000 + 100_000);
        }
        assert_eq!(p.link(1_000_000).goodput_bytes_per_s, Some(2.5e6));
        for i in 0..25 {
            let t = 1_000_000 + i * 100_000;
            p.sent(60_000, t, t + 100_000);
        }
        let l = p.link(3_500_000);
        let r = l.goodput_bytes_per_s.unwrap();
        assert!((r - 0.6e6).abs() < 1.0, "{r}");
        assert_eq!(l.send_ms, Some(100.0));
        // Long after, nothing is known.
        let idle = p.link(10_000_000);
        assert_eq!((idle.goodput_bytes_per_s, idle.send_ms), (None, None));
    }

    #[test]
    fn queue_length_bytes_and_delay_are_reported_and_capacity_holds() {
        let mut p = UplinkPolicy::new(DELTA, 2, true);
        p.push(task(1, 0, 300), 1_000);
        assert!(p.has_room());
        p.push(task(2, 0, 200), 3_000);
        assert!(!p.has_room());
        let l = p.link(5_000);
        assert_eq!((l.queued, l.queued_bytes), (2, 500));
        assert!(matches!(p.next(5_000), Next::Send(_)));
        assert!(matches!(p.next(5_000), Next::Send(_)));
        // Waited 4 ms and 2 ms.
        let l = p.link(5_000);
        assert_eq!((l.queued, l.queued_bytes), (0, 0));
        assert_eq!(l.queueing_delay_ms, Some(3.0));
        assert!(p.has_room() && p.is_empty());
    }

    #[test]
    fn pop_expired_takes_only_the_dead() {
        let mut p = UplinkPolicy::new(DELTA, 8, true);
        p.push(task(1, 0, 5), 0);
        p.push(task(2, 50_000, 7), 0);
        assert!(p.pop_expired(DELTA).is_none());
        assert_eq!(p.pop_expired(DELTA + 1).map(|t| t.origin), Some(1));
        assert!(p.pop_expired(DELTA + 1).is_none());
        assert_eq!((p.len(), p.link(0).queued_bytes), (1, 7));
    }

    #[test]
    fn drain_hands_back_everything_waiting() {
        let mut p = UplinkPolicy::new(DELTA, 8, true);
        for o in 1..=3 {
            p.push(task(o, 0, 1), 0);
        }
        let mut left: Vec<u32> = p.drain().map(|t| t.origin).collect();
        left.sort_unstable();
        assert_eq!(left, vec![1, 2, 3]);
        assert!(matches!(p.next(0), Next::Idle));
        assert_eq!(p.link(0).queued_bytes, 0);
    }
}
