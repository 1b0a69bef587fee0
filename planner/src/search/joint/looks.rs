//! The per-UAV lookahead of every node of the joint A* ([`super`]), stored
//! as what changed at each node, so that a child bounds again only the UAVs
//! its decision can change.
//!
//! A node's lookahead of an open UAV is the first valid candidate of that
//! UAV's value-sorted list (or where the scan stopped at its limit). A child
//! adds one decision of one UAV: that UAV's state changes, so its lookahead
//! is scanned again from the start; every other UAV keeps its state, and a
//! child only ever gives out more (one window and one pack, at one
//! station). A candidate refused at the parent stays refused at the child,
//! so the parent's answer stays the child's unless the new window overlaps
//! it or the new pack was that station's last; only then is the scan
//! resumed just after it, with the count of candidates examined carried on,
//! which gives exactly what a scan from the start would (same candidates
//! refused, same stopping place at the scan limit).
//!
//! A node stores only the looks that differ from its parent's (one or two
//! on average), in one arena beside the nodes'; the root stores all. The
//! walk that reads a node's state off its chain ([`super::Scratch::walk`])
//! reads its looks too: the first one met per UAV, going up, is the
//! node's. The arena is reserved once ([`LookStore::reserve`]:
//! [`LOOKS_PER_NODE`] per node of the budget) and never grows: a child that
//! finds it full stores none, and a node whose chain lacks some is bounded
//! from scratch, as every child was before, its children then storing all
//! their looks. The dive uses the arena as a stack.

/// Looks reserved per node of the budget ([`super::Limits::max_nodes`]):
/// the survey fleets store 1.5 per node, the congested random ones 2-3.
pub const LOOKS_PER_NODE: usize = 2;
/// Bytes of one stored look.
pub const LOOK_BYTES: usize = std::mem::size_of::<Look>();
const _: () = assert!(LOOK_BYTES == 24);
/// The candidate found cannot be taken away by a window or pack.
pub(super) const NO_STATION: u16 = u16::MAX;
/// A node that stored no looks (the arena was full).
pub(super) const NO_LOOKS: u16 = u16::MAX;

/// One UAV's lookahead at one node.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Look {
    /// What it adds to the bound (inf: no valid next decision).
    pub value: f64,
    /// Option index of the candidate found (with a station): its window
    /// follows from it and the UAV's state, which the children keep.
    pub opt: u32,
    /// Scan position just after the candidate found.
    pub resume: u32,
    /// Candidates the scan had examined, the one found included.
    pub examined: u32,
    /// Station of the candidate found, or [`NO_STATION`] when nothing given
    /// out later can change the answer: the UAV is finished or may finish,
    /// the scan stopped at its limit, or nothing is left.
    pub station: u16,
    /// Position of its UAV among the run's active UAVs (in the arena).
    pub at: u16,
}

impl Look {
    /// A finished UAV, or one that may finish: adds 0, never rescanned.
    pub const SETTLED: Look = Look {
        value: 0.0,
        opt: 0,
        resume: 0,
        examined: 0,
        station: NO_STATION,
        at: 0,
    };

    /// An answer no later window changes, adding `value`.
    pub fn fixed(value: f64) -> Look {
        Look {
            value,
            ..Look::SETTLED
        }
    }
}

/// The arena and the looks of the node at hand.
#[derive(Debug, Default)]
pub(super) struct LookStore {
    /// Node n's looks are `arena[n.looks_at..][..n.looks_len]`.
    arena: Vec<Look>,
    /// Looks the arena may hold (what was reserved).
    cap: usize,
    /// Tests: hold at most this many, to reach the full arena.
    #[cfg(test)]
    pub cap_for_tests: Option<usize>,
    /// The looks of the node last walked, one per active UAV.
    pub cur: Vec<Look>,
    /// `cur` holds them: every UAV's was found on the chain, or they were
    /// bounded from scratch ([`LookStore::scratch`]).
    pub valid: bool,
    /// `cur` was bounded from scratch: a child stores all its looks.
    from_scratch: bool,
    /// Per active UAV, the walk that found its look.
    seen: Vec<u32>,
    walk: u32,
    found: usize,
    /// The child being bounded: its looks that may differ from `cur` (the
    /// others are `cur`'s), and which of them do.
    pub trial: Vec<Look>,
    diff: Vec<u16>,
    /// Active UAVs of the run.
    width: usize,
    /// Parents bounded from scratch, UAVs other than the changed one
    /// scanned again for a child, and children that found the arena full
    /// (for tests and benchmarks).
    pub scratch_bounds: u64,
    pub rescans: u64,
    pub unstored: u64,
    /// Most looks stored at once in the run.
    peak: usize,
}

impl LookStore {
    /// Room for runs of up to `uavs` active UAVs and `nodes` stored nodes.
    pub fn reserve(&mut self, uavs: usize, nodes: usize) {
        let n = uavs + nodes.saturating_mul(LOOKS_PER_NODE);
        self.arena.clear();
        if self.arena.capacity() < n {
            self.arena.reserve_exact(n);
        }
        self.cap = n;
        #[cfg(test)]
        if let Some(c) = self.cap_for_tests {
            self.cap = c.min(n);
        }
        for v in [&mut self.cur, &mut self.trial] {
            v.clear();
            v.resize(uavs, Look::SETTLED);
        }
        self.seen.clear();
        self.seen.resize(uavs, 0);
        self.diff.clear();
        self.diff.reserve(uavs);
        self.width = 0;
    }

    /// A new run with `active` UAVs: nothing stored.
    pub fn start_run(&mut self, active: usize) {
        self.width = active;
        self.arena.clear();
        self.valid = false;
        self.scratch_bounds = 0;
        self.rescans = 0;
        self.unstored = 0;
        self.peak = 0;
    }

    /// Bytes reserved.
    pub fn bytes(&self) -> usize {
        (self.arena.capacity() + self.cur.capacity() + self.trial.capacity())
            * std::mem::size_of::<Look>()
            + self.seen.capacity() * 4
            + self.diff.capacity() * 2
    }

    /// Most bytes of the arena in use at once since the run started.
    pub fn peak_bytes(&self) -> usize {
        self.peak.max(self.arena.len()) * std::mem::size_of::<Look>()
    }

    /// Start reading a chain, from its last node up.
    pub fn begin_walk(&mut self) {
        self.walk = self.walk.wrapping_add(1);
        if self.walk == 0 {
            self.seen.iter_mut().for_each(|s| *s = 0);
            self.walk = 1;
        }
        self.found = 0;
        self.valid = true;
        self.from_scratch = false;
    }

    /// The looks a node of the chain stored (`at`, `len` of the node).
    pub fn read(&mut self, at: u32, len: u16) {
        if !self.valid || self.found == self.width {
            return;
        }
        if len == NO_LOOKS {
            self.valid = false; // some UAV's look may be lost with it
            return;
        }
        for l in &self.arena[at as usize..at as usize + len as usize] {
            let i = l.at as usize;
            if self.seen[i] != self.walk {
                self.seen[i] = self.walk;
                self.cur[i] = *l;
                self.found += 1;
            }
        }
    }

    /// The chain is read: `valid` says whether `cur` is the node's.
    pub fn end_walk(&mut self) {
        self.valid = self.valid && self.found == self.width;
    }

    /// `cur` was just set from scratch: valid, and stored whole by children.
    pub fn scratch(&mut self) {
        self.valid = true;
        self.from_scratch = true;
        self.scratch_bounds += 1;
    }

    /// Start bounding a child.
    pub fn begin_trial(&mut self) {
        self.diff.clear();
    }

    /// The child's look of active UAV `i`, when it may differ from the
    /// parent's.
    pub fn set_trial(&mut self, i: usize, mut look: Look) {
        look.at = i as u16;
        self.trial[i] = look;
        if look != self.cur[i] {
            self.diff.push(i as u16);
        }
    }

    /// Store all of `cur`, for the root: returns its (at, len).
    pub fn store_cur(&mut self) -> (u32, u16) {
        let at = self.arena.len();
        if at + self.width > self.cap {
            return (0, NO_LOOKS);
        }
        for i in 0..self.width {
            let mut l = self.cur[i];
            l.at = i as u16;
            self.arena.push(l);
        }
        (at as u32, self.width as u16)
    }

    /// Store the looks of the child last bounded (those that differ from
    /// its parent's, or all when the parent's were bounded from scratch):
    /// its (at, len), `len` [`NO_LOOKS`] when the arena is full.
    pub fn store_trial(&mut self) -> (u32, u16) {
        let at = self.arena.len();
        let n = if self.from_scratch {
            self.width
        } else {
            self.diff.len()
        };
        if at + n > self.cap {
            self.unstored += 1;
            return (0, NO_LOOKS);
        }
        if self.from_scratch {
            // The parent's looks, `at` set, and the child's own over them.
            self.arena.extend_from_slice(&self.cur[..self.width]);
            for &i in &self.diff {
                self.arena[at + i as usize] = self.trial[i as usize];
            }
        } else {
            for &i in &self.diff {
                self.arena.push(self.trial[i as usize]);
            }
        }
        (at as u32, n as u16)
    }

    /// Take back what the nodes from `at` on stored (a dive popped to
    /// there).
    pub fn truncate(&mut self, at: u32) {
        self.peak = self.peak.max(self.arena.len());
        self.arena.truncate(at as usize);
    }

    /// Keep only the first `len` looks (the root's, for A* after a dive).
    pub fn keep(&mut self, len: usize) {
        self.peak = self.peak.max(self.arena.len());
        self.arena.truncate(len);
    }
}
