//! A child's lookahead bound from its parent's, UAV by UAV ([`super::looks`]
//! says why it equals the bound computed from scratch,
//! [`Scratch::bound`]).

use super::looks::{Look, NO_STATION};
use super::scratch::Scan;
use super::windows::overlap;
use super::{NO_UAV, Node, Scratch, UavState, World};

impl Scratch {
    /// UAV `u`'s lookahead in state `st`: a scan from candidate position
    /// `from`, `examined` candidates examined already (0, 0: from scratch).
    fn look(&mut self, w: World, u: u16, st: &UavState, from: u32, examined: u32) -> Look {
        match self.scan(w, u, st, from, examined, self.lookahead_scan) {
            // Finishing needs no window: nothing given out changes it.
            Scan::Found(0, _, _) => Look::SETTLED,
            Scan::Found(pos, c, examined) => Look {
                value: c.value,
                opt: c.opt,
                resume: pos + 1,
                examined,
                station: w.tables[u as usize].options[c.opt as usize].station,
                at: 0,
            },
            Scan::Limit(lb) => Look::fixed(lb),
            Scan::Exhausted => Look::fixed(f64::INFINITY),
        }
    }

    /// Make the looks of the node walked last ([`Scratch::walk`]) those
    /// in hand: read off its chain, else bounded from scratch now.
    pub(super) fn ensure_looks(&mut self, w: World) {
        if self.looks.valid {
            return;
        }
        for i in 0..self.active.len() {
            let u = self.active[i];
            let st = self.states[u as usize];
            let look = if st.finished {
                Look::SETTLED
            } else {
                self.look(w, u, &st, 0, 0)
            };
            self.looks.cur[i] = Look {
                at: i as u16,
                ..look
            };
        }
        self.looks.scratch();
    }

    /// The walked node's f without its branching UAV's lookahead: a child
    /// that adds value v to that UAV has f >= this + v. Needs
    /// [`Scratch::ensure_looks`].
    pub(super) fn base(&self, node: &Node) -> f64 {
        node.f - self.looks.cur[self.pos_of[node.branch as usize] as usize].value
    }

    /// The lookahead bound of the walked node from its looks in hand, as
    /// [`Scratch::bound`] gives it: (sum, UAV to branch on, its share).
    pub(super) fn bound_of_looks(&self) -> (f64, u16, f64) {
        let mut sum = 0.0;
        let mut branch = NO_UAV;
        let mut branch_deadline = f64::INFINITY;
        let mut branch_look = 0.0;
        for (i, &u) in self.active.iter().enumerate() {
            let st = &self.states[u as usize];
            if st.finished {
                continue;
            }
            let look = self.looks.cur[i].value;
            if look == f64::INFINITY {
                return (f64::INFINITY, NO_UAV, 0.0);
            }
            sum += look;
            if branch == NO_UAV || st.deadline < branch_deadline {
                branch = u;
                branch_deadline = st.deadline;
                branch_look = look;
            }
        }
        (sum, branch, branch_look)
    }

    /// [`Scratch::bound`] of a child of the walked node (its looks in
    /// hand): UAV `changed.0` now in state `changed.1`, and `given` the
    /// window it took (its pack already counted in `used`, the window
    /// pushed). Only that UAV is scanned again, and the UAVs whose
    /// candidate the window overlaps or whose station it emptied; their
    /// looks are left in the trial (the others are the parent's).
    pub(super) fn bound_child(
        &mut self,
        w: World,
        changed: (u16, UavState),
        given: Option<(u16, [f64; 2])>,
    ) -> (f64, u16, f64) {
        let (cu, cs) = changed;
        // Whether the window or pack given out takes away a candidate.
        let (gs, gwin, emptied) = match given {
            Some((s, win)) => {
                let st = &w.scn.stations[s as usize];
                (s, win, self.used[s as usize] >= st.batteries)
            }
            None => (NO_STATION, [0.0; 2], false),
        };
        self.looks.begin_trial();
        let mut sum = 0.0;
        let mut branch = NO_UAV;
        let mut branch_deadline = f64::INFINITY;
        let mut branch_look = 0.0;
        for i in 0..self.active.len() {
            let u = self.active[i];
            let st = if u == cu { cs } else { self.states[u as usize] };
            if st.finished {
                if u == cu {
                    self.looks.set_trial(i, Look::SETTLED); // it finished now
                }
                continue;
            }
            let look = if u == cu {
                let look = self.look(w, u, &st, 0, 0);
                self.looks.set_trial(i, look);
                look
            } else {
                let p = self.looks.cur[i];
                let taken = p.station == gs
                    && gs != NO_STATION
                    && (emptied || {
                        // Where the scan found it: the same arrival.
                        let t = &w.tables[u as usize];
                        let o = &t.options[p.opt as usize];
                        let arrive = t.cum_t[o.k as usize] + st.delay + o.to_t;
                        let station = &w.scn.stations[gs as usize];
                        overlap(&w.scn.window(station, arrive), &gwin)
                    });
                if taken {
                    self.looks.rescans += 1;
                    let look = self.look(w, u, &st, p.resume, p.examined);
                    self.looks.set_trial(i, look);
                    look
                } else {
                    p // the parent's, unchanged: nothing to store
                }
            };
            if look.value == f64::INFINITY {
                return (f64::INFINITY, NO_UAV, 0.0);
            }
            sum += look.value;
            if branch == NO_UAV || st.deadline < branch_deadline {
                branch = u;
                branch_deadline = st.deadline;
                branch_look = look.value;
            }
        }
        (sum, branch, branch_look)
    }

    /// In tests that ask for it: the incremental bound of a child must be
    /// the bound from scratch, bit for bit.
    #[cfg(test)]
    pub(super) fn verify_child(
        &mut self,
        w: World,
        changed: (u16, UavState),
        got: (f64, u16, f64),
    ) {
        if !self.verify {
            return;
        }
        let full = self.bound(w, Some(changed));
        self.verified += 1;
        if full.0.is_finite() || got.0.is_finite() {
            assert_eq!(full, got, "incremental lookahead against the full rescan");
        }
    }
}
