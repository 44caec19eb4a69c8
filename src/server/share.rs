//! Per-key fair share of the pool: each caller (API key) may hold at most an equal share of
//! the jobs the pool takes at once (queued and running) while other keys are active, and a key
//! alone may take them all. Checked once from the headers, before a body is read, and again
//! when the job is queued (the uploads that raced past the first check).

use super::error::ApiError;
use super::metrics::Metrics;
use std::collections::HashMap;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// Who is calling: the name of the caller's key, or `anonymous` on a server without keys (all
/// callers then share one lane, as before keys existed).
#[derive(Clone, Debug, PartialEq, Eq, Hash)]
pub struct Caller(pub Arc<str>);

impl Caller {
    pub fn anonymous() -> Caller {
        Caller(Arc::from("anonymous"))
    }

    pub fn name(&self) -> &str {
        &self.0
    }
}

struct Held {
    jobs: usize,
    last_seen: Instant,
}

/// The jobs each key holds, against the pool's capacity.
pub struct Shares {
    /// Jobs the pool takes at once: workers plus queue.
    capacity: usize,
    /// A key that held a job or asked within this long still counts as active, so a caller
    /// with a request every few hundred ms keeps its share between requests.
    window: Duration,
    held: Mutex<HashMap<Caller, Held>>,
    metrics: Arc<Metrics>,
}

/// One job's place in the pool; given back when dropped.
pub struct Ticket {
    shares: Arc<Shares>,
    caller: Caller,
}

impl Drop for Ticket {
    fn drop(&mut self) {
        let mut held = self.shares.held.lock().unwrap();
        let jobs = held.get_mut(&self.caller).map_or(0, |h| {
            h.jobs -= 1;
            h.last_seen = Instant::now();
            h.jobs
        });
        self.shares.set_gauge(&self.caller, jobs);
    }
}

impl Shares {
    pub fn new(capacity: usize, window: Duration, metrics: Arc<Metrics>) -> Arc<Shares> {
        Arc::new(Shares {
            capacity: capacity.max(1),
            window,
            held: Mutex::new(HashMap::new()),
            metrics,
        })
    }

    fn set_gauge(&self, caller: &Caller, jobs: usize) {
        self.metrics
            .key_jobs
            .with_label_values(&[caller.name()])
            .set(jobs as i64);
    }

    /// Where `caller` stands; marks it seen. Keys holding jobs or seen within the window share
    /// the capacity equally (at least one job each).
    fn look(&self, held: &mut HashMap<Caller, Held>, caller: &Caller) -> Counts {
        let now = Instant::now();
        held.retain(|c, h| h.jobs > 0 || c == caller || now - h.last_seen < self.window);
        let active = held.len() + usize::from(!held.contains_key(caller));
        let share = (self.capacity / active).max(1);
        let total = held.values().map(|h| h.jobs).sum();
        let over = held
            .iter()
            .filter(|(c, h)| *c != caller && h.jobs > share)
            .max_by_key(|(_, h)| h.jobs)
            .map(|(c, _)| c.clone());
        let h = held.entry(caller.clone()).or_insert(Held {
            jobs: 0,
            last_seen: now,
        });
        h.last_seen = now;
        Counts {
            mine: h.jobs,
            share,
            total,
            over,
        }
    }

    /// Why a job of `caller` may not be taken now (counted by key), if it may not. A full pool
    /// does not refuse a caller within its share while another key holds more than its own:
    /// that key's newest queued job makes room.
    fn refusal(&self, caller: &Caller, c: &Counts) -> Option<ApiError> {
        let refused = if c.total >= self.capacity && c.over.is_none() {
            ApiError::Overloaded { retry_after_s: 1 }
        } else if c.mine >= c.share {
            ApiError::OverShare {
                key: caller.name().to_string(),
                share: c.share,
                retry_after_s: 1,
            }
        } else {
            return None;
        };
        self.refused(caller);
        Some(refused)
    }

    /// Counts a refusal (or a displaced job) against `caller`.
    pub fn refused(&self, caller: &Caller) {
        self.metrics
            .key_refused
            .with_label_values(&[caller.name()])
            .inc();
    }

    /// Refuses with 429 when `caller` holds its share or the pool is full; takes nothing.
    pub fn check(&self, caller: &Caller) -> Result<(), ApiError> {
        let counts = self.look(&mut self.held.lock().unwrap(), caller);
        self.refusal(caller, &counts).map_or(Ok(()), Err)
    }

    /// A place for one job of `caller`, or 429 as `check`. On a full pool the place names the
    /// key over its share whose newest queued job must give way (else the place is dropped).
    pub fn take(self: &Arc<Self>, caller: &Caller) -> Result<Place, ApiError> {
        let mut held = self.held.lock().unwrap();
        let counts = self.look(&mut held, caller);
        if let Some(e) = self.refusal(caller, &counts) {
            return Err(e);
        }
        if let Some(h) = held.get_mut(caller) {
            h.jobs += 1;
        }
        drop(held);
        self.set_gauge(caller, counts.mine + 1);
        let displace = (counts.total >= self.capacity)
            .then(|| counts.over.map(|c| (c, counts.share)))
            .flatten();
        Ok(Place {
            ticket: Ticket {
                shares: self.clone(),
                caller: caller.clone(),
            },
            displace,
        })
    }
}

/// Where a caller stands against its share.
struct Counts {
    mine: usize,
    share: usize,
    total: usize,
    /// Another key holding more than its share (the one holding most).
    over: Option<Caller>,
}

/// A job's place: its ticket, and on a full pool the key (and its share) whose newest queued
/// job gives way to it.
pub struct Place {
    pub ticket: Ticket,
    pub displace: Option<(Caller, usize)>,
}

#[cfg(test)]
mod tests {
    use super::*;

    fn caller(n: &str) -> Caller {
        Caller(Arc::from(n))
    }

    fn take(shares: &Arc<Shares>, c: &Caller) -> Ticket {
        let place = shares.take(c).unwrap();
        assert!(place.displace.is_none());
        place.ticket
    }

    #[test]
    fn a_key_alone_takes_all_and_two_keys_split_it() {
        let shares = Shares::new(6, Duration::from_secs(60), Arc::new(Metrics::new()));
        let (a, b) = (caller("flood"), caller("light"));
        // Alone, a key takes the whole capacity (work-conserving); then the pool is full.
        let mut flood: Vec<Ticket> = (0..6).map(|_| take(&shares, &a)).collect();
        assert!(matches!(shares.take(&a), Err(ApiError::Overloaded { .. })));
        // A second key arrives while the first holds everything: it gets a place, and the
        // flood's newest queued job (it holds 6, over its new share of 3) gives way.
        assert!(shares.check(&b).is_ok());
        let first = shares.take(&b).unwrap();
        assert_eq!(first.displace, Some((a.clone(), 3)));
        flood.pop();
        // From now on the flood is held to half.
        flood.truncate(3);
        assert!(matches!(
            shares.take(&a),
            Err(ApiError::OverShare { share: 3, .. })
        ));
        assert!(shares.check(&a).is_err());
        let light: Vec<Ticket> = (0..2).map(|_| take(&shares, &b)).collect();
        // Both at their share and the pool full: nobody is over, so it is plainly full.
        assert!(matches!(shares.take(&b), Err(ApiError::Overloaded { .. })));
        drop((first, light, flood));
        assert!(shares.check(&b).is_ok());
    }

    #[test]
    fn a_full_pool_with_every_key_within_its_share_refuses() {
        let shares = Shares::new(2, Duration::from_secs(60), Arc::new(Metrics::new()));
        let t1 = take(&shares, &caller("x"));
        let t2 = take(&shares, &caller("y"));
        assert!(matches!(
            shares.take(&caller("z")),
            Err(ApiError::Overloaded { .. })
        ));
        drop((t1, t2));
    }

    #[test]
    fn a_quiet_key_stops_holding_a_share_after_the_window() {
        let shares = Shares::new(4, Duration::from_millis(30), Arc::new(Metrics::new()));
        let (a, b) = (caller("a"), caller("b"));
        drop(take(&shares, &b));
        let held: Vec<Ticket> = (0..2).map(|_| take(&shares, &a)).collect();
        assert!(shares.take(&a).is_err(), "b is active: a holds half");
        std::thread::sleep(Duration::from_millis(60));
        let more: Vec<Ticket> = (0..2).map(|_| take(&shares, &a)).collect();
        assert_eq!(held.len() + more.len(), 4, "b went quiet: a takes all");
    }
}
