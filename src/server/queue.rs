//! The jobs waiting for a worker, one lane per caller: a free worker takes the oldest job of
//! the caller with the fewest jobs running, and among those of the one served longest ago
//! (round robin; a caller that had nothing queued goes first), so a caller with one request
//! is not served after another caller's backlog. Its length is bounded by the shares'
//! tickets, not here.

use super::share::Caller;
use std::collections::{HashMap, VecDeque};
use std::sync::{Condvar, Mutex};
use std::time::Duration;

struct Lane<T> {
    waiting: VecDeque<(u64, T)>,
    running: usize,
    /// When a worker last took a job of this lane (in pops; 0: not since the lane opened).
    served: u64,
}

struct Lanes<T> {
    lanes: HashMap<Caller, Lane<T>>,
    /// Arrival order across lanes (ties between equally served callers go to the oldest).
    next: u64,
    pops: u64,
    closed: bool,
}

impl<T> Lanes<T> {
    /// A lane with nothing waiting or running is dropped (a new one opens unserved).
    fn forget_if_idle(&mut self, caller: &Caller) {
        if self
            .lanes
            .get(caller)
            .is_some_and(|l| l.running == 0 && l.waiting.is_empty())
        {
            self.lanes.remove(caller);
        }
    }
}

/// What a worker gets from the queue.
pub enum Next<T> {
    Job(Caller, T),
    /// Nothing came within the wait asked for.
    Idle,
    /// Closed and empty: the worker stops.
    Closed,
}

pub struct FairQueue<T> {
    inner: Mutex<Lanes<T>>,
    wake: Condvar,
}

impl<T> Default for FairQueue<T> {
    fn default() -> Self {
        FairQueue {
            inner: Mutex::new(Lanes {
                lanes: HashMap::new(),
                next: 0,
                pops: 0,
                closed: false,
            }),
            wake: Condvar::new(),
        }
    }
}

impl<T> FairQueue<T> {
    /// Queues `job` in `caller`'s lane; gives it back when the queue is closed.
    pub fn push(&self, caller: &Caller, job: T) -> Result<(), T> {
        let mut q = self.inner.lock().unwrap();
        if q.closed {
            return Err(job);
        }
        let seq = q.next;
        q.next += 1;
        q.lanes
            .entry(caller.clone())
            .or_insert_with(|| Lane {
                waiting: VecDeque::new(),
                running: 0,
                served: 0,
            })
            .waiting
            .push_back((seq, job));
        drop(q);
        self.wake.notify_one();
        Ok(())
    }

    /// The next job to run, counted as running in its lane until `done`; waits for one (at
    /// most `idle`, when given), and says `Closed` once the queue is closed and empty.
    pub fn next(&self, idle: Option<Duration>) -> Next<T> {
        let mut q = self.inner.lock().unwrap();
        loop {
            let pops = q.pops + 1;
            let picked = q
                .lanes
                .iter_mut()
                .filter(|(_, l)| !l.waiting.is_empty())
                .min_by_key(|(_, l)| (l.running, l.served, l.waiting[0].0))
                .and_then(|(c, lane)| {
                    let (_, job) = lane.waiting.pop_front()?;
                    lane.running += 1;
                    lane.served = pops;
                    Some((c.clone(), job))
                });
            if let Some((caller, job)) = picked {
                q.pops = pops;
                return Next::Job(caller, job);
            }
            if q.closed {
                return Next::Closed;
            }
            q = match idle {
                None => self.wake.wait(q).unwrap(),
                Some(d) => {
                    let (q, timeout) = self.wake.wait_timeout(q, d).unwrap();
                    if timeout.timed_out() {
                        return Next::Idle;
                    }
                    q
                }
            };
        }
    }

    /// Takes back `caller`'s newest waiting job (to make room for a caller within its share).
    pub fn evict_newest(&self, caller: &Caller) -> Option<T> {
        let mut q = self.inner.lock().unwrap();
        let lane = q.lanes.get_mut(caller)?;
        let (_, job) = lane.waiting.pop_back()?;
        q.forget_if_idle(caller);
        Some(job)
    }

    /// A job `next` gave for `caller` has ended.
    pub fn done(&self, caller: &Caller) {
        let mut q = self.inner.lock().unwrap();
        if let Some(lane) = q.lanes.get_mut(caller) {
            lane.running = lane.running.saturating_sub(1);
            q.forget_if_idle(caller);
        }
    }

    /// Takes no more jobs; `next` hands out what is queued, then `Closed`.
    pub fn close(&self) {
        self.inner.lock().unwrap().closed = true;
        self.wake.notify_all();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::Arc;

    fn caller(n: &str) -> Caller {
        Caller(Arc::from(n))
    }

    /// The next job, waiting as long as it takes; `None` once closed and empty.
    fn pop<T>(q: &FairQueue<T>) -> Option<(Caller, T)> {
        match q.next(None) {
            Next::Job(c, j) => Some((c, j)),
            Next::Closed => None,
            Next::Idle => unreachable!("no timeout was asked for"),
        }
    }

    #[test]
    fn the_caller_with_fewest_running_goes_first_then_round_robin() {
        let q = FairQueue::default();
        let (flood, light) = (caller("flood"), caller("light"));
        for k in 0..4 {
            q.push(&flood, k).unwrap();
        }
        // Two workers take the flood's first two jobs; then the light caller's one job
        // arrives behind two more of the flood's.
        assert_eq!(pop(&q), Some((flood.clone(), 0)));
        assert_eq!(pop(&q), Some((flood.clone(), 1)));
        q.push(&light, 100).unwrap();
        q.done(&flood);
        assert_eq!(
            pop(&q),
            Some((light.clone(), 100)),
            "light has none running"
        );
        q.done(&flood);
        q.done(&light);
        assert_eq!(q.evict_newest(&flood), Some(3), "the newest gives way");
        assert_eq!(q.evict_newest(&light), None);
        assert_eq!(pop(&q), Some((flood.clone(), 2)));
    }

    #[test]
    fn one_worker_alternates_between_backlogs_and_a_newcomer_goes_next() {
        let q = FairQueue::default();
        let (a, b, c) = (caller("a"), caller("b"), caller("c"));
        for k in 0..3 {
            q.push(&a, k).unwrap();
        }
        q.push(&b, 10).unwrap();
        q.push(&b, 11).unwrap();
        let mut order = Vec::new();
        for step in 0..5 {
            let (who, job) = pop(&q).unwrap();
            if step == 1 {
                // c's one job arrives while b's first runs: it is next, before a's second.
                q.push(&c, 20).unwrap();
            }
            q.done(&who);
            order.push(job);
        }
        assert_eq!(order, [0, 10, 20, 1, 11]);
    }

    #[test]
    fn close_hands_out_what_is_queued_then_stops_and_refuses() {
        let q = Arc::new(FairQueue::default());
        let c = caller("a");
        q.push(&c, 1).unwrap();
        q.close();
        assert_eq!(q.push(&c, 2), Err(2));
        assert_eq!(pop(&q), Some((c.clone(), 1)));
        assert_eq!(pop(&q), None);
        // A worker waiting on an empty queue is woken by close.
        let q2 = Arc::new(FairQueue::<u8>::default());
        let w = {
            let q2 = q2.clone();
            std::thread::spawn(move || pop(&q2))
        };
        std::thread::sleep(std::time::Duration::from_millis(20));
        q2.close();
        assert_eq!(w.join().unwrap(), None);
    }
}
