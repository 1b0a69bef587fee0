//! Reading a node's state off its chain, and the candidates and lookahead
//! bound of the joint A* ([`super`]): the per-node work, apart from the
//! search loops that drive it.

#[cfg(test)]
use super::NO_UAV;
use super::looks::NO_LOOKS;
use super::{
    Cand, DeadEnd, ENERGY_EPS, FINISH, Node, ROOT, Refusals, Scratch, SearchResult, UNSET,
    UavState, UavTable, World,
};

impl UavState {
    pub(super) const START: UavState = UavState {
        node: UNSET,
        finished: false,
        next_k: 0,
        budget: 0.0,
        delay: 0.0,
        deadline: 0.0,
    };

    pub(super) fn start(t: &UavTable, tmax: f64) -> UavState {
        UavState {
            node: UNSET,
            finished: t.n == 0,
            next_k: 0,
            budget: t.start_budget,
            delay: 0.0,
            deadline: t.start_budget * tmax,
        }
    }

    pub(super) fn after_swap(t: &UavTable, tmax: f64, opt: u32, delay: f64, node: u32) -> UavState {
        let o = &t.options[opt as usize];
        let k = o.k as usize;
        UavState {
            node,
            finished: false,
            next_k: o.k + 1,
            budget: o.budget,
            delay,
            deadline: t.cum_t[k] + delay + (o.budget - t.cum_soc[k]) * tmax,
        }
    }
}

/// How a candidate scan ended.
pub(super) enum Scan {
    /// A valid candidate at this position, and the candidates examined by
    /// then (it included).
    Found(u32, Cand, u32),
    /// None left.
    Exhausted,
    /// Stopped at the scan limit; the value is a lower bound on what is left.
    Limit(f64),
}

impl Scratch {
    /// Set up a run: its active UAVs, the others finished for good, the
    /// fixed windows by station.
    pub(super) fn start_run(&mut self, w: World) {
        self.active.clear();
        for (ui, s) in self.states.iter_mut().enumerate() {
            *s = UavState::start(&w.tables[ui], w.scn.uavs[ui].max_flight_time_s);
            if w.sub.active[ui] {
                self.active.push(ui as u16);
            } else {
                s.finished = true;
            }
        }
        self.windows.set_fixed(w.sub.fixed);
        for (i, &u) in self.active.iter().enumerate() {
            self.pos_of[u as usize] = i as u16;
        }
        self.looks.start_run(self.active.len());
    }

    /// Read the state of the chain ending at `from` (UNSET: the root):
    /// the active UAVs' states, the chain's windows, and the looks its
    /// nodes stored (the rest was set by [`Scratch::start_run`]).
    pub(super) fn walk(&mut self, w: World, nodes: &[Node], from: u32) {
        for &ui in &self.active {
            let ui = ui as usize;
            self.states[ui] = UavState::start(&w.tables[ui], w.scn.uavs[ui].max_flight_time_s);
        }
        self.windows.clear_chain();
        self.used.copy_from_slice(w.sub.fixed_used);
        self.refusals = Refusals::default();
        self.looks.begin_walk();
        let mut i = from;
        while i != UNSET {
            let n = &nodes[i as usize];
            self.looks.read(n.looks_at, n.looks_len);
            if n.opt != ROOT {
                let u = n.uav as usize;
                if self.states[u].node == UNSET {
                    self.states[u] = if n.opt == FINISH {
                        UavState {
                            node: i,
                            finished: true,
                            ..self.states[u]
                        }
                    } else {
                        let tmax = w.scn.uavs[u].max_flight_time_s;
                        UavState::after_swap(&w.tables[u], tmax, n.opt, n.delay, i)
                    };
                }
                if n.opt != FINISH {
                    let o = &w.tables[u].options[n.opt as usize];
                    let st = &w.scn.stations[o.station as usize];
                    self.windows.push(o.station, w.scn.window(st, n.arrive));
                    self.used[o.station as usize] += 1;
                }
            }
            i = n.parent;
        }
        self.looks.end_walk();
    }

    /// The first valid next decision of UAV `u` in state `st`, from
    /// candidate position `from` on, examining at most `limit` candidates
    /// (`examined` of them already, by a scan this one resumes).
    pub(super) fn scan(
        &mut self,
        w: World,
        u: u16,
        st: &UavState,
        from: u32,
        examined: u32,
        limit: u32,
    ) -> Scan {
        let t = &w.tables[u as usize];
        let mut pos = from;
        if pos == 0 {
            if t.can_finish(st.budget) {
                let c = Cand {
                    opt: FINISH,
                    value: 0.0,
                    energy: 0.0,
                    arrive: f64::NAN,
                    delay: st.delay,
                };
                return Scan::Found(0, c, examined);
            }
            pos = 1;
        }
        // need >= C[k], so no option beyond the last point the budget
        // reaches without a swap fits it: k in next_k..=k_max, or skipped.
        let reach = t.cum_soc.partition_point(|&c| c <= st.budget);
        let (lo, hi) = match reach {
            0 => (1, 0), // nothing fits
            r => (st.next_k, r as u32 - 1),
        };
        let len = t.by_value.len();
        let mut examined = examined;
        while (pos as usize - 1) < len {
            let i = pos as usize - 1;
            if examined >= limit {
                return Scan::Limit(t.options[t.by_value[i] as usize].value());
            }
            // Skip the entries out of the k range as the loop would, one
            // examined each, never past the limit.
            let j = t.skip_out_of_reach(i, (limit - examined) as usize, lo, hi);
            examined += (j - i) as u32;
            pos += (j - i) as u32;
            if j >= len || examined >= limit {
                continue;
            }
            examined += 1;
            if t.by_value_need[j] > st.budget {
                pos += 1;
                continue;
            }
            let oi = t.by_value[j];
            let o = &t.options[oi as usize];
            let si = o.station as usize;
            let station = &w.scn.stations[si];
            if self.used[si] >= station.batteries {
                self.refusals.no_battery += 1;
                pos += 1;
                continue;
            }
            let arrive = t.cum_t[o.k as usize] + st.delay + o.to_t;
            let win = w.scn.window(station, arrive);
            // The UAV's delay is fixed in this state, so a window too early
            // for the pad stays too early in every completion: refusing it
            // keeps the lookahead a lower bound.
            if !station.pad_free_for(w.scn.uavs[u as usize].id, win) {
                self.refusals.busy += 1;
                self.refusals.busy_station = Some(o.station);
                pos += 1;
                continue;
            }
            if self.windows.clash(o.station, win) {
                self.refusals.window += 1;
                pos += 1;
                continue;
            }
            let c = Cand {
                opt: oi,
                value: o.value(),
                energy: o.energy,
                arrive,
                delay: st.delay + o.to_t + o.back_t + station.swap_time_s,
            };
            return Scan::Found(pos, c, examined);
        }
        Scan::Exhausted
    }

    /// The reference the incremental bound ([`Scratch::bound_child`]) is
    /// tested against: every open UAV scanned from scratch.
    ///
    /// Lookahead bound of every open UAV with the chain's windows, UAV
    /// `changed.0` in state `changed.1`: (sum, UAV to branch on, its share).
    /// The sum is inf when some open UAV has no valid next decision.
    #[cfg(test)]
    pub(super) fn bound(&mut self, w: World, changed: Option<(u16, UavState)>) -> (f64, u16, f64) {
        let mut sum = 0.0;
        let mut branch = NO_UAV;
        let mut branch_deadline = f64::INFINITY;
        let mut branch_look = 0.0;
        for i in 0..self.active.len() {
            let ui = self.active[i] as usize;
            let st = match changed {
                Some((cu, cs)) if cu as usize == ui => cs,
                _ => self.states[ui],
            };
            if st.finished {
                continue;
            }
            let look = match self.scan(w, ui as u16, &st, 0, 0, self.lookahead_scan) {
                Scan::Found(_, c, _) => c.value,
                Scan::Limit(lb) => lb,
                Scan::Exhausted => return (f64::INFINITY, NO_UAV, 0.0),
            };
            sum += look;
            if branch == NO_UAV || st.deadline < branch_deadline {
                branch = ui as u16;
                branch_deadline = st.deadline;
                branch_look = look;
            }
        }
        (sum, branch, branch_look)
    }

    /// The next child of `node` (at index `at`) from candidate position
    /// `from` on that could beat `best`: (position, key for its later
    /// siblings, child). Needs [`Scratch::walk`] of `at`; the child's
    /// looks are left in the trial, for
    /// [`super::looks::LookStore::store_trial`].
    pub(super) fn next_child(
        &mut self,
        w: World,
        at: u32,
        node: &Node,
        from: u32,
        best: f64,
    ) -> Option<(u32, f64, Node)> {
        let u = node.branch;
        // Its looks, before the child's window is given out; the scans
        // leave the refusals of this UAV's own candidates (for a dead end)
        // as they were.
        let saved = self.refusals;
        self.ensure_looks(w);
        self.refusals = saved;
        let base = self.base(node);
        let st = self.states[u as usize];
        let tmax = w.scn.uavs[u as usize].max_flight_time_s;
        let mut pos = from;
        loop {
            let Scan::Found(p, c, _) = self.scan(w, u, &st, pos, 0, u32::MAX) else {
                return None;
            };
            pos = p + 1;
            let key = base + c.value;
            if key >= best - ENERGY_EPS {
                return None; // it and every later candidate cannot improve
            }
            let (next, window) = if c.opt == FINISH {
                (
                    UavState {
                        finished: true,
                        ..st
                    },
                    None,
                )
            } else {
                let t = &w.tables[u as usize];
                let s = t.options[c.opt as usize].station;
                let win = w.scn.window(&w.scn.stations[s as usize], c.arrive);
                (
                    UavState::after_swap(t, tmax, c.opt, c.delay, UNSET - 1),
                    Some((s, win)),
                )
            };
            if let Some((s, win)) = window {
                self.windows.push(s, win);
                self.used[s as usize] += 1;
            }
            let saved = self.refusals;
            let bound = self.bound_child(w, (u, next), window);
            #[cfg(test)]
            self.verify_child(w, (u, next), bound);
            let (look, branch, _) = bound;
            self.refusals = saved;
            if let Some((s, _)) = window {
                self.windows.pop();
                self.used[s as usize] -= 1;
            }
            let g = node.g + c.energy;
            let f = g + look;
            if !f.is_finite() || f >= best - ENERGY_EPS {
                continue;
            }
            let child = Node {
                g,
                f,
                looks_at: 0,
                looks_len: NO_LOOKS,
                arrive: c.arrive,
                delay: c.delay,
                parent: at,
                opt: c.opt,
                uav: u,
                branch,
                depth: node.depth + 1,
            };
            return Some((p, key, child));
        }
    }

    /// Remember the deepest node whose UAV had no valid next step at all.
    pub(super) fn note_dead_end(&self, node: &Node, result: &mut SearchResult) {
        if result.dead_end.is_some_and(|d| d.depth >= node.depth) {
            return;
        }
        let u = node.branch as usize;
        let st = &self.states[u];
        result.dead_end = Some(DeadEnd {
            depth: node.depth,
            uav: u,
            at_k: (st.node != UNSET).then(|| st.next_k - 1),
            refusals: self.refusals,
        });
    }
}
