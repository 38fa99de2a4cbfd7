//! A bounded queue between a producer that must never wait (the shared-memory side, or Zenoh's
//! receive callback) and a consumer that may be slow (the network, the disk): when it is full
//! the oldest message goes, and every one that went is counted.
//!
//! ```
//! use attitude_bridge::queue::DropOldest;
//! use std::time::Duration;
//! let q = DropOldest::new(2);
//! for i in 0..5 { q.push(i); }
//! assert_eq!(q.dropped(), 3);
//! assert_eq!(q.pop_all(Duration::ZERO), Some(vec![3, 4]));
//! q.close();
//! assert_eq!(q.pop_all(Duration::from_secs(1)), None);
//! ```

use std::collections::VecDeque;
use std::sync::{Condvar, Mutex, MutexGuard};
use std::time::Duration;

/// The queue; share it with an `Arc`.
#[derive(Debug)]
pub struct DropOldest<T> {
    state: Mutex<State<T>>,
    ready: Condvar,
    capacity: usize,
}

#[derive(Debug)]
struct State<T> {
    items: VecDeque<T>,
    dropped: u64,
    pushed: u64,
    closed: bool,
}

impl<T> DropOldest<T> {
    /// A queue of at most `capacity` messages (at least 1).
    pub fn new(capacity: usize) -> Self {
        let capacity = capacity.max(1);
        Self {
            state: Mutex::new(State {
                items: VecDeque::with_capacity(capacity.min(1 << 16)),
                dropped: 0,
                pushed: 0,
                closed: false,
            }),
            ready: Condvar::new(),
            capacity,
        }
    }

    fn lock(&self) -> MutexGuard<'_, State<T>> {
        // A panicking holder cannot leave the deque half-changed: keep going with it.
        self.state.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Appends `item`, dropping the oldest when full. Returns whether one was dropped.
    pub fn push(&self, item: T) -> bool {
        let mut s = self.lock();
        s.pushed += 1;
        let dropped = if s.items.len() >= self.capacity {
            s.items.pop_front();
            s.dropped += 1;
            true
        } else {
            false
        };
        s.items.push_back(item);
        drop(s);
        self.ready.notify_one();
        dropped
    }

    /// Takes everything queued, waiting up to `timeout` for something to arrive. `Some(empty)`
    /// on a timeout; `None` once the queue is closed and empty.
    pub fn pop_all(&self, timeout: Duration) -> Option<Vec<T>> {
        let mut s = self.lock();
        if s.items.is_empty() && !s.closed && !timeout.is_zero() {
            s = self
                .ready
                .wait_timeout_while(s, timeout, |s| s.items.is_empty() && !s.closed)
                .map(|(g, _)| g)
                .unwrap_or_else(|p| p.into_inner().0);
        }
        if s.items.is_empty() && s.closed {
            return None;
        }
        Some(s.items.drain(..).collect())
    }

    /// No more pushes are coming: the consumer gets what is left, then `None`.
    pub fn close(&self) {
        self.lock().closed = true;
        self.ready.notify_all();
    }

    /// Messages dropped so far.
    pub fn dropped(&self) -> u64 {
        self.lock().dropped
    }

    /// Messages pushed so far (dropped ones included).
    pub fn pushed(&self) -> u64 {
        self.lock().pushed
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::Arc;

    #[test]
    fn a_consumer_waiting_on_an_empty_queue_wakes_for_a_push_from_another_thread() {
        let q = Arc::new(DropOldest::new(4));
        let producer = {
            let q = Arc::clone(&q);
            std::thread::spawn(move || {
                std::thread::sleep(Duration::from_millis(20));
                q.push(7u32);
            })
        };
        let got = q.pop_all(Duration::from_secs(30)).unwrap();
        assert_eq!(got, vec![7]);
        producer.join().unwrap();
    }

    #[test]
    fn what_is_left_at_close_is_still_delivered() {
        let q = DropOldest::new(4);
        q.push(1);
        q.close();
        assert_eq!(q.pop_all(Duration::ZERO), Some(vec![1]));
        assert_eq!(q.pop_all(Duration::ZERO), None);
        assert_eq!((q.pushed(), q.dropped()), (1, 0));
    }
}
