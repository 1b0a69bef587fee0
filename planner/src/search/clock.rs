//! When a search must stop: a [`Clock`] the search asks every
//! [`CLOCK_EVERY`] steps, so a test can expire it after a set number of
//! checks instead of racing the wall clock, and a [`Deadline`] for real use.

use std::time::{Duration, Instant};

/// Search steps (dive steps or A* expansions) between two questions to the
/// clock: a wall-clock read costs about as much as a tenth of a step, so
/// the deadline is overshot by at most this many steps.
pub const CLOCK_EVERY: u32 = 16;

/// Tells a search whether its time is up. Once it has said yes, the search
/// stops asking; it never needs to say yes twice.
///
/// Any `FnMut() -> bool` is a clock, which is how tests make one that
/// expires after a set number of checks:
///
/// ```
/// use planner::search::Clock;
/// let mut checks = 0;
/// let mut clock = move || {
///     checks += 1;
///     checks > 2
/// };
/// assert!(!clock.expired() && !clock.expired());
/// assert!(clock.expired());
/// ```
pub trait Clock {
    /// Whether the time is up now.
    fn expired(&mut self) -> bool;
}

impl<F: FnMut() -> bool> Clock for F {
    fn expired(&mut self) -> bool {
        self()
    }
}

/// A wall-clock deadline, or none.
#[derive(Debug, Clone, Copy)]
pub struct Deadline {
    end: Option<Instant>,
}

impl Deadline {
    /// Expires `limit` from now; never without a limit.
    ///
    /// ```
    /// use planner::search::{Clock, Deadline};
    /// use std::time::Duration;
    /// assert!(!Deadline::after(None).expired());
    /// assert!(Deadline::after(Some(Duration::ZERO)).expired());
    /// assert!(!Deadline::after(Some(Duration::from_secs(3600))).expired());
    /// ```
    pub fn after(limit: Option<Duration>) -> Self {
        Deadline {
            end: limit.and_then(|l| Instant::now().checked_add(l)),
        }
    }
}

impl Clock for Deadline {
    fn expired(&mut self) -> bool {
        self.end.is_some_and(|end| Instant::now() >= end)
    }
}

/// A clock that never expires: the node budget alone stops the search.
#[derive(Debug, Clone, Copy, Default)]
pub struct Never;

impl Clock for Never {
    fn expired(&mut self) -> bool {
        false
    }
}

/// Asks a clock every [`CLOCK_EVERY`] steps and remembers its answer, so
/// every phase of one solve sees the same expiry.
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct Timer {
    steps: u32,
    expired: bool,
}

impl Timer {
    /// Count one step; whether the time is up.
    #[inline]
    pub(crate) fn step(&mut self, clock: &mut dyn Clock) -> bool {
        if !self.expired {
            self.steps += 1;
            if self.steps >= CLOCK_EVERY {
                self.steps = 0;
                self.expired = clock.expired();
            }
        }
        self.expired
    }

    pub(crate) fn expired(&self) -> bool {
        self.expired
    }
}
