//! A* over the joint state of the fleet, allocation-free once started.
//!
//! A node adds one decision for one UAV: its next swap, or "no more swaps".
//! Which UAV a node decides for is a fixed function of the node (the open
//! UAV whose SoC would reach min_soc first), so every set of swaps is built
//! in exactly one order and the search space is a tree: no permutations of
//! one plan, and no merging of states that differ in station windows or
//! batteries, because states are never merged at all.
//!
//! Nodes live in an arena reserved once; each holds its parent's index and
//! the one decision it adds, and the state of a node (where each UAV is, the
//! windows and batteries each station has given out, and each UAV's
//! lookahead answer, stored where it changed: `joint/looks.rs`) is read by walking
//! its chain to the root. That walk is over the chain only: the UAVs that do
//! not plan in a run (improving 4 of 128) are set up once per run, their
//! fixed windows sorted per station once ([`windows`]), and a clash test
//! reads only its station's windows near its own, by binary search. The open list is a binary heap of small cursors
//! `(key, depth, node, next)`: "node's children from position `next` of its
//! UAV's candidate list". Candidates are sorted once per UAV by the bound
//! they add, so a node generates one child per pop, best first, and a
//! cursor's key is a lower bound on every child it has not yet generated
//! (partial expansion). Ties break toward deeper nodes, then newer ones.
//!
//! The heuristic of a node sums, over the UAVs still open, the cheapest next
//! decision that is still possible given the windows and batteries the node
//! has already given out (plus that UAV's own relaxed cost-to-go after it):
//! a one-step lookahead on top of the per-UAV relaxation. It stays a lower
//! bound, since every completion makes one of those next decisions and
//! given-out windows never go away, and it never decreases from a node to its
//! children, so A* with it returns an optimal plan.
//!
//! A station's pad held now (`Station::free_at_s`, a UAV landing, swapping
//! or parked there) is one more window given out from the start: a swap
//! whose blocking window would start before it is refused like a clash.

use std::cmp::Ordering;
use std::collections::BinaryHeap;

mod lookahead;
mod looks;
mod scratch;
#[cfg(test)]
mod tests;
mod windows;

use super::clock::{Clock, Never, Timer};
use super::relax::UavTable;
use crate::model::Scenario;
use looks::NO_LOOKS;

/// Objective values closer than this are equal (SoC).
pub const ENERGY_EPS: f64 = 1e-9;

pub(crate) const ROOT: u32 = u32::MAX;
pub(crate) const FINISH: u32 = u32::MAX - 1;
const NO_UAV: u16 = u16::MAX;
const UNSET: u32 = u32::MAX;

/// One decision in the search tree.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Node {
    /// Energy of the decisions so far.
    g: f64,
    /// g + lookahead bound of every open UAV.
    f: f64,
    /// Station arrival time of this swap; unused for FINISH and the root.
    arrive: f64,
    /// Accumulated delay of `uav` after this decision.
    delay: f64,
    parent: u32,
    /// Option index into the UAV's table, FINISH or ROOT.
    opt: u32,
    uav: u16,
    /// UAV whose decision the children add; NO_UAV when all are done.
    branch: u16,
    depth: u32,
    /// The looks that changed at this node ([`looks`]): `looks_len` of
    /// them from `looks_at` in the look arena, or [`looks::NO_LOOKS`].
    looks_at: u32,
    looks_len: u16,
}

/// An entry of the open list.
#[derive(Debug, Clone, Copy)]
struct Cursor {
    /// Lower bound on every child not yet generated.
    key: f64,
    depth: u32,
    node: u32,
    /// Next candidate position (0 = finish, i >= 1 = by_value[i - 1]).
    next: u32,
}

impl PartialEq for Cursor {
    fn eq(&self, o: &Self) -> bool {
        self.cmp(o) == Ordering::Equal
    }
}
impl Eq for Cursor {}
impl PartialOrd for Cursor {
    fn partial_cmp(&self, o: &Self) -> Option<Ordering> {
        Some(self.cmp(o))
    }
}
impl Ord for Cursor {
    /// BinaryHeap pops the greatest: lowest key, then deepest, then newest.
    fn cmp(&self, o: &Self) -> Ordering {
        o.key
            .total_cmp(&self.key)
            .then(self.depth.cmp(&o.depth))
            .then(self.node.cmp(&o.node))
    }
}

/// Per-UAV state read off a chain.
#[derive(Debug, Clone, Copy)]
struct UavState {
    /// Last decision's node, or UNSET for the start.
    node: u32,
    finished: bool,
    /// First route index the next swap may use.
    next_k: u32,
    budget: f64,
    delay: f64,
    /// Time the SoC would reach min_soc flying on: the branching key.
    deadline: f64,
}

/// A possible next decision of one UAV.
#[derive(Debug, Clone, Copy)]
struct Cand {
    /// Option index, or FINISH.
    opt: u32,
    /// What it adds to the UAV's bound: energy + relaxed cost-to-go.
    value: f64,
    energy: f64,
    arrive: f64,
    delay: f64,
}

/// Why candidates were refused at a node (for explaining infeasibility).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Refusals {
    pub no_battery: u32,
    pub window: u32,
    /// Candidates whose window would start before their station's pad is free.
    pub busy: u32,
    /// The station of the last such candidate.
    pub busy_station: Option<u16>,
}

/// The deepest dead end met: a node at which a UAV had no valid next step.
#[derive(Debug, Clone, Copy)]
pub struct DeadEnd {
    pub depth: u32,
    pub uav: usize,
    /// Route index the UAV was at (its last swap's k), None at its start.
    pub at_k: Option<u32>,
    pub refusals: Refusals,
}

/// What a search run produced.
#[derive(Debug, Clone)]
pub struct SearchResult {
    /// Whether a plan was found ([`Search::best`] holds it).
    pub found: bool,
    /// Energy of the best plan.
    pub energy: f64,
    /// Proven lower bound on the optimum.
    pub bound: f64,
    /// Whether the search finished (best is optimal, or none exists).
    pub complete: bool,
    /// Whether it stopped because its clock expired (then not `complete`).
    pub timed_out: bool,
    pub expanded: u64,
    pub generated: u64,
    pub peak_bytes: usize,
    pub dead_end: Option<DeadEnd>,
}

/// Search limits.
#[derive(Debug, Clone, Copy)]
pub struct Limits {
    /// Nodes the A* arena holds; the search stops when it is full.
    pub max_nodes: usize,
    /// Steps of the depth-first dive that looks for a first plan.
    pub dive_steps: usize,
    /// Candidates a lookahead examines before it settles for a lower bound.
    pub lookahead_scan: u32,
    /// Wall time one solve may take ([`super::Planner::solve`]); on expiry
    /// it returns the best plan found and its proven bound.
    pub time_limit: Option<std::time::Duration>,
}

impl Limits {
    /// Bytes one node costs in the arena, the open list and the arena of
    /// its lookahead (what changed at the node, `joint/looks.rs`: reserved
    /// for 2 UAVs).
    pub const BYTES_PER_NODE: usize = std::mem::size_of::<Node>()
        + std::mem::size_of::<Cursor>()
        + looks::LOOKS_PER_NODE * looks::LOOK_BYTES;

    /// Nodes that fit in `bytes`.
    pub fn nodes_for_bytes(bytes: usize) -> usize {
        bytes / Self::BYTES_PER_NODE
    }
}

impl Default for Limits {
    fn default() -> Self {
        Limits {
            max_nodes: Self::nodes_for_bytes(64 << 20),
            dive_steps: 20_000,
            lookahead_scan: 256,
            time_limit: None,
        }
    }
}

/// Reusable search buffers: reserved in [`Search::prepare`], never grown by
/// [`Search::run`].
#[derive(Debug, Default)]
pub struct Search {
    nodes: Vec<Node>,
    heap: BinaryHeap<Cursor>,
    /// The dive's path from the root, a stack: `dive[i].parent == i - 1`.
    dive: Vec<Node>,
    dive_next: Vec<u32>,
    sc: Scratch,
    /// Best plan so far, as (uav, option) decisions.
    best: Vec<(u16, u32)>,
    best_energy: f64,
    /// Nodes reserved by [`Search::prepare`].
    max_nodes: usize,
    /// Nodes this run may use: its limits' `max_nodes`, at most the reserve.
    run_nodes: usize,
    /// Most cursors the open list held in the last run.
    peak_heap: usize,
    /// Deepest the dive went in the last run.
    peak_dive: usize,
    /// The whole problem's sub-problem parts, kept to avoid allocating.
    all_active: Vec<bool>,
    no_fixed_used: Vec<u32>,
    /// The clock's answer since [`Search::prepare`]: one expiry ends every
    /// later run of the solve at once.
    timer: Timer,
}

/// State read off one chain by [`Scratch::walk`].
#[derive(Debug, Default)]
struct Scratch {
    states: Vec<UavState>,
    /// The UAVs that plan in this run: only their states are read off a
    /// chain and bounded (improving 4 UAVs of 128 costs 4, not 128).
    active: Vec<u16>,
    /// Blocking windows given out (fixed and the chain's), by station.
    windows: windows::StationWindows,
    /// Swaps given out per station.
    used: Vec<u32>,
    refusals: Refusals,
    lookahead_scan: u32,
    /// Position of each active UAV in `active`.
    pos_of: Vec<u16>,
    /// The lookahead of every node, per UAV ([`looks`]).
    looks: looks::LookStore,
    /// Tests: check every incremental bound against the full one.
    #[cfg(test)]
    verify: bool,
    #[cfg(test)]
    verified: u64,
}

/// Read-only inputs of a run.
#[derive(Clone, Copy)]
struct World<'a> {
    scn: &'a Scenario,
    tables: &'a [UavTable],
    sub: &'a SubProblem<'a>,
}

/// Part of a scenario to search: some UAVs plan, the others' swaps stay as
/// they are and only occupy their stations. The whole problem is every UAV
/// active, nothing fixed and no incumbent.
#[derive(Debug, Clone, Copy)]
pub struct SubProblem<'a> {
    /// Per UAV: does it plan? (Inactive UAVs count as finished.)
    pub active: &'a [bool],
    /// Blocking windows of the inactive UAVs' swaps, with their station.
    pub fixed: &'a [(u16, [f64; 2])],
    /// Swaps of the inactive UAVs per station.
    pub fixed_used: &'a [u32],
    /// Energy of the active UAVs' current plan: only cheaper plans count.
    pub incumbent: f64,
}

impl Search {
    /// Reserve every buffer for this scenario and these limits.
    pub fn prepare(&mut self, scn: &Scenario, tables: &[UavTable], limits: &Limits) {
        let total_batteries: usize = scn.stations.iter().map(|s| s.batteries as usize).sum();
        let total_points: usize = tables.iter().map(|t| t.n).sum();
        let max_swaps = total_batteries.min(total_points);
        let max_depth = max_swaps + scn.uavs.len();
        self.max_nodes = limits.max_nodes.max(1);
        reserve_exact(&mut self.nodes, self.max_nodes);
        self.heap.clear();
        if self.heap.capacity() < self.max_nodes + 2 {
            self.heap.reserve_exact(self.max_nodes + 2);
        }
        reserve_exact(&mut self.dive, max_depth + 1);
        reserve_exact(&mut self.dive_next, max_depth + 1);
        // One more than the swaps, for the window a lookahead tries out.
        self.sc.windows.reserve(scn.stations.len(), max_swaps + 1);
        reserve_exact(&mut self.sc.active, scn.uavs.len());
        self.sc.pos_of.clear();
        self.sc.pos_of.resize(scn.uavs.len(), 0);
        // The arena's nodes or the dive's, whichever is more.
        let stored = self.max_nodes.max(max_depth + 1);
        self.sc.looks.reserve(scn.uavs.len(), stored);
        reserve_exact(&mut self.best, max_depth);
        self.sc.states.clear();
        self.sc.states.resize(scn.uavs.len(), UavState::START);
        self.sc.used.clear();
        self.sc.used.resize(scn.stations.len(), 0);
        self.all_active.clear();
        self.all_active.resize(scn.uavs.len(), true);
        self.no_fixed_used.clear();
        self.no_fixed_used.resize(scn.stations.len(), 0);
        self.timer = Timer::default();
    }

    /// Whether a clock given to a run since [`Search::prepare`] expired.
    pub fn timed_out(&self) -> bool {
        self.timer.expired()
    }

    /// The best plan of the last run as `(uav index, option index)` swaps of
    /// its active UAVs, in no particular order (valid when `found`).
    pub fn best(&self) -> &[(u16, u32)] {
        &self.best
    }

    /// Bytes reserved by [`Search::prepare`].
    pub fn reserved_bytes(&self) -> usize {
        self.nodes.capacity() * std::mem::size_of::<Node>()
            + self.heap.capacity() * std::mem::size_of::<Cursor>()
            + self.sc.looks.bytes()
    }

    /// Run the search on the whole problem. Allocates nothing: every buffer
    /// was reserved by [`Search::prepare`], which must have been called with
    /// the same inputs.
    pub fn run(&mut self, scn: &Scenario, tables: &[UavTable], limits: &Limits) -> SearchResult {
        self.run_until(scn, tables, limits, &mut Never)
    }

    /// [`Search::run`] until `clock` expires (asked every
    /// [`super::CLOCK_EVERY`] steps): then `timed_out`, not `complete`,
    /// with the best plan found so far and a proven bound. Allocates
    /// nothing, like [`Search::run`].
    ///
    /// ```
    /// use planner::generate::{RandomParams, random};
    /// use planner::scenario::{MissionSource, build};
    /// use planner::search::{Limits, Search, relax::relax};
    /// let p = RandomParams { seed: 1, uavs: 16, ..RandomParams::default() };
    /// let file = random(&p).unwrap();
    /// let scn = build(&file, "r".as_ref(), MissionSource::Memory(&[]), "r").unwrap();
    /// let tables = relax(&scn);
    /// let limits = Limits::default();
    /// let mut search = Search::default();
    /// search.prepare(&scn, &tables, &limits);
    /// // Expired at the first question: a few steps, then a bound only.
    /// let r = search.run_until(&scn, &tables, &limits, &mut || true);
    /// assert!(r.timed_out && !r.complete && search.timed_out());
    /// assert!(r.bound.is_finite());
    /// ```
    pub fn run_until(
        &mut self,
        scn: &Scenario,
        tables: &[UavTable],
        limits: &Limits,
        clock: &mut dyn Clock,
    ) -> SearchResult {
        let active = std::mem::take(&mut self.all_active);
        let fixed_used = std::mem::take(&mut self.no_fixed_used);
        let sub = SubProblem {
            active: &active,
            fixed: &[],
            fixed_used: &fixed_used,
            incumbent: f64::INFINITY,
        };
        let r = self.run_sub_until(scn, tables, limits, &sub, clock);
        self.all_active = active;
        self.no_fixed_used = fixed_used;
        r
    }

    /// Run the search on a sub-problem: `found` only when a plan of the
    /// active UAVs beats `sub.incumbent`; `bound` is a lower bound on the
    /// sub-problem's optimum (the incumbent itself when `complete` and not
    /// `found`). Allocates nothing, like [`Search::run`].
    pub fn run_sub(
        &mut self,
        scn: &Scenario,
        tables: &[UavTable],
        limits: &Limits,
        sub: &SubProblem,
    ) -> SearchResult {
        self.run_sub_until(scn, tables, limits, sub, &mut Never)
    }

    /// [`Search::run_sub`] until `clock` expires, as [`Search::run_until`].
    pub fn run_sub_until(
        &mut self,
        scn: &Scenario,
        tables: &[UavTable],
        limits: &Limits,
        sub: &SubProblem,
        clock: &mut dyn Clock,
    ) -> SearchResult {
        let w = World { scn, tables, sub };
        self.nodes.clear();
        self.heap.clear();
        self.best.clear();
        self.best_energy = sub.incumbent;
        self.run_nodes = limits.max_nodes.clamp(1, self.max_nodes.max(1));
        self.peak_heap = 0;
        self.peak_dive = 0;
        self.sc.lookahead_scan = limits.lookahead_scan.max(1);
        self.sc.start_run(w);
        let root = self.root(w);
        let mut result = SearchResult {
            found: false,
            energy: f64::INFINITY,
            bound: root.f,
            complete: true,
            timed_out: false,
            expanded: 0,
            generated: 1,
            peak_bytes: 0,
            dead_end: None,
        };
        if !root.f.is_finite() {
            return result; // some UAV cannot finish even alone
        }
        if root.branch == NO_UAV {
            if root.g < self.best_energy - ENERGY_EPS {
                self.best_energy = 0.0; // nothing to decide
            }
        } else if self.timer.expired() {
            result.complete = false; // an earlier run used the time up
        } else {
            let exhausted = self.dive_from_root(w, root, limits.dive_steps, &mut result, clock);
            tracing::debug!(
                root_f = root.f,
                dive_best = self.best_energy,
                exhausted,
                "dive done"
            );
            if !exhausted && !self.timer.expired() {
                self.astar(w, root, &mut result, clock);
            }
        }
        if self.timer.expired() && !result.complete {
            result.timed_out = true;
        }
        // The incumbent is only ever replaced by something cheaper.
        result.found = self.best_energy < sub.incumbent;
        if result.found {
            result.energy = self.best_energy;
        }
        if result.complete {
            result.bound = self.best_energy;
        }
        result.peak_bytes = self.nodes.len() * std::mem::size_of::<Node>()
            + self.peak_heap * std::mem::size_of::<Cursor>()
            + self.peak_dive * (std::mem::size_of::<Node>() + std::mem::size_of::<u32>())
            + self.sc.looks.peak_bytes();
        tracing::debug!(
            nodes = self.nodes.len(),
            looks_bytes = self.sc.looks.peak_bytes(),
            scratch_bounds = self.sc.looks.scratch_bounds,
            rescans = self.sc.looks.rescans,
            unstored = self.sc.looks.unstored,
            "lookahead"
        );
        result
    }

    fn astar(&mut self, w: World, root: Node, result: &mut SearchResult, clock: &mut dyn Clock) {
        // What the dive stored is gone; the root's looks come first.
        let root_looks = if root.looks_len == NO_LOOKS {
            0
        } else {
            root.looks_len as usize
        };
        self.sc.looks.keep(root_looks);
        self.nodes.push(root);
        self.heap.push(Cursor {
            key: root.f,
            depth: 0,
            node: 0,
            next: 0,
        });
        let mut peak_heap = 1usize;
        while let Some(c) = self.heap.pop() {
            if c.key >= self.best_energy - ENERGY_EPS {
                self.heap.push(c); // the rest cannot beat the incumbent
                break;
            }
            if self.timer.step(clock) {
                self.heap.push(c); // keep its bound; the time is up
                result.complete = false;
                break;
            }
            result.expanded += 1;
            let node = self.nodes[c.node as usize];
            self.sc.walk(w, &self.nodes, c.node);
            let found = self
                .sc
                .next_child(w, c.node, &node, c.next, self.best_energy);
            let Some((pos, key, child)) = found else {
                if c.next == 0 {
                    self.sc.note_dead_end(&node, result);
                }
                continue;
            };
            let sibling = Cursor {
                key,
                depth: c.depth,
                node: c.node,
                next: pos + 1,
            };
            if child.branch == NO_UAV {
                result.generated += 1;
                record_goal(&mut self.best, &self.nodes, c.node, &child);
                self.best_energy = child.f;
                self.heap.push(sibling);
                continue;
            }
            if self.nodes.len() >= self.run_nodes {
                self.heap.push(c); // keep its bound; the budget is spent
                result.complete = false;
                break;
            }
            let id = self.nodes.len() as u32;
            let mut child = child;
            (child.looks_at, child.looks_len) = self.sc.looks.store_trial();
            self.nodes.push(child);
            result.generated += 1;
            self.heap.push(Cursor {
                key: child.f,
                depth: child.depth,
                node: id,
                next: 0,
            });
            self.heap.push(sibling);
            peak_heap = peak_heap.max(self.heap.len());
        }
        if !result.complete {
            let open_min = self.heap.peek().map_or(f64::INFINITY, |c| c.key);
            result.bound = open_min.min(self.best_energy).max(root.f);
        }
        self.peak_heap = peak_heap;
    }

    /// Depth-first branch and bound from the root for at most `steps` steps:
    /// best child first, so its first leaf is the greedy plan; later leaves
    /// only replace it when cheaper. Gives A* an incumbent to prune with.
    /// Returns whether it searched the whole tree (then its best is optimal).
    fn dive_from_root(
        &mut self,
        w: World,
        root: Node,
        steps: usize,
        result: &mut SearchResult,
        clock: &mut dyn Clock,
    ) -> bool {
        self.dive.clear();
        self.dive_next.clear();
        self.dive.push(root);
        self.dive_next.push(0);
        for _ in 0..steps {
            let Some(&top) = self.dive.last() else {
                return true;
            };
            if self.timer.step(clock) {
                result.complete = false;
                return false;
            }
            let at = (self.dive.len() - 1) as u32;
            let from = self.dive_next[at as usize];
            result.expanded += 1;
            self.sc.walk(w, &self.dive, at);
            match self.sc.next_child(w, at, &top, from, self.best_energy) {
                Some((pos, _, child)) => {
                    result.generated += 1;
                    self.dive_next[at as usize] = pos + 1;
                    if child.branch == NO_UAV {
                        record_goal(&mut self.best, &self.dive, at, &child);
                        self.best_energy = child.f;
                    } else if self.dive.len() < self.dive.capacity() {
                        let mut child = child;
                        (child.looks_at, child.looks_len) = self.sc.looks.store_trial();
                        self.dive.push(child);
                        self.dive_next.push(0);
                        self.peak_dive = self.peak_dive.max(self.dive.len());
                    }
                }
                None => {
                    if from == 0 {
                        self.sc.note_dead_end(&top, result);
                    }
                    if top.looks_len != NO_LOOKS {
                        self.sc.looks.truncate(top.looks_at); // a stack
                    }
                    self.dive.pop();
                    self.dive_next.pop();
                }
            }
        }
        self.dive.is_empty()
    }

    fn root(&mut self, w: World) -> Node {
        self.sc.walk(w, &[], UNSET);
        let mut root = Node {
            g: 0.0,
            f: 0.0,
            arrive: f64::NAN,
            delay: 0.0,
            parent: UNSET,
            opt: ROOT,
            uav: NO_UAV,
            branch: NO_UAV,
            depth: 0,
            looks_at: 0,
            looks_len: NO_LOOKS,
        };
        self.sc.ensure_looks(w);
        let (f, branch, _) = self.sc.bound_of_looks();
        root.f = f;
        root.branch = branch;
        (root.looks_at, root.looks_len) = self.sc.looks.store_cur();
        root
    }
}

/// Store the plan ending in `child` (whose parent is `parent` in `nodes`).
fn record_goal(best: &mut Vec<(u16, u32)>, nodes: &[Node], parent: u32, child: &Node) {
    best.clear();
    let mut push = |n: &Node| {
        if n.opt != FINISH && n.opt != ROOT {
            best.push((n.uav, n.opt));
        }
    };
    push(child);
    let mut i = parent;
    while i != UNSET {
        let n = &nodes[i as usize];
        push(n);
        i = n.parent;
    }
}

fn reserve_exact<T>(v: &mut Vec<T>, n: usize) {
    v.clear();
    if v.capacity() < n {
        v.reserve_exact(n);
    }
}
