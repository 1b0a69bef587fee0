//! PX4's own battery failsafe against the planner's reserve: a vehicle
//! whose BAT_CRIT_THR or BAT_EMERGEN_THR is at or above `planner.min_soc`
//! returns or lands before the plan's swap, whatever the plan says.

use std::collections::HashMap;

use shared_types::ipc::VehicleState;

/// PX4's battery thresholds that act on their own, whatever the plan:
/// BAT_CRIT_THR (by default Return) and BAT_EMERGEN_THR (Land).
pub const FAILSAFE_PARAMS: [&str; 2] = ["BAT_CRIT_THR", "BAT_EMERGEN_THR"];

/// A vehicle whose PX4 battery failsafe acts at or above the planner's
/// reserve: PX4 would return or land before the plan's swap.
#[derive(Debug, Clone, PartialEq)]
pub struct FailsafeConflict {
    /// The vehicle.
    pub sysid: u8,
    /// One of [`FAILSAFE_PARAMS`].
    pub param: &'static str,
    /// The vehicle's value of `param`, as a fraction.
    pub threshold: f32,
}

/// The thresholds of `s` that `min_soc` is not above.
pub fn failsafe_conflicts(min_soc: f64, s: &VehicleState) -> Vec<FailsafeConflict> {
    FAILSAFE_PARAMS
        .iter()
        .filter_map(|&param| {
            let threshold = s.param(param)?;
            (min_soc <= f64::from(threshold)).then_some(FailsafeConflict {
                sysid: s.sysid,
                param,
                threshold,
            })
        })
        .collect()
}

/// The thresholds last seen per vehicle, to warn once per change.
pub(crate) type SeenThresholds = HashMap<u8, [Option<f32>; 2]>;

/// Warns about `s`'s thresholds when they differ from those last seen
/// (so once when they arrive, whether at start-up or later, and again if
/// they change).
pub(crate) fn check_failsafe(min_soc: f64, s: &VehicleState, seen: &mut SeenThresholds) {
    let now = FAILSAFE_PARAMS.map(|p| s.param(p));
    if now.iter().all(Option::is_none) || seen.insert(s.sysid, now) == Some(now) {
        return;
    }
    for c in failsafe_conflicts(min_soc, s) {
        tracing::warn!(
            sysid = c.sysid,
            param = c.param,
            threshold = c.threshold,
            min_soc,
            "planner.min_soc {min_soc} is not above vehicle {}'s {} {}: PX4's battery \
             failsafe would act before the plan's reserve",
            c.sysid,
            c.param,
            c.threshold
        );
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    #[test]
    fn reserve_not_above_a_px4_threshold_is_a_conflict() {
        let mut s = VehicleState::unknown(3);
        assert!(failsafe_conflicts(0.2, &s).is_empty(), "unknown thresholds");
        s.bat_crit_thr = 0.07;
        s.bat_emergen_thr = 0.05;
        assert!(failsafe_conflicts(0.2, &s).is_empty());
        assert_eq!(
            failsafe_conflicts(0.06, &s),
            vec![FailsafeConflict {
                sysid: 3,
                param: "BAT_CRIT_THR",
                threshold: 0.07
            }]
        );
        let both = failsafe_conflicts(0.05, &s);
        assert_eq!(
            both.iter().map(|c| c.param).collect::<Vec<_>>(),
            ["BAT_CRIT_THR", "BAT_EMERGEN_THR"],
            "equal is not above"
        );
        s.bat_crit_thr = 0.25;
        s.bat_emergen_thr = f32::NAN;
        let c = failsafe_conflicts(0.2, &s);
        assert_eq!(
            (c.len(), c[0].param, c[0].threshold),
            (1, "BAT_CRIT_THR", 0.25)
        );
    }

    /// A writer the test's log goes into.
    #[derive(Clone, Default)]
    pub(crate) struct Buf(pub std::sync::Arc<std::sync::Mutex<Vec<u8>>>);

    impl std::io::Write for Buf {
        fn write(&mut self, b: &[u8]) -> std::io::Result<usize> {
            self.0.lock().unwrap().extend_from_slice(b);
            Ok(b.len())
        }
        fn flush(&mut self) -> std::io::Result<()> {
            Ok(())
        }
    }

    /// What `f` logs, as text.
    pub(crate) fn logged(f: impl FnOnce()) -> String {
        let buf = Buf::default();
        let writer = buf.clone();
        let sub = tracing_subscriber::fmt()
            .with_ansi(false)
            .with_writer(move || writer.clone())
            .finish();
        tracing::subscriber::with_default(sub, f);
        String::from_utf8(buf.0.lock().unwrap().clone()).unwrap()
    }

    #[test]
    fn thresholds_are_warned_about_when_they_arrive_or_change() {
        let mut seen = SeenThresholds::new();
        let text = logged(|| {
            let mut s = VehicleState::unknown(2);
            check_failsafe(0.2, &s, &mut seen);
            assert!(seen.is_empty(), "nothing known: nothing checked");
            s.bat_crit_thr = 0.25;
            for _ in 0..3 {
                check_failsafe(0.2, &s, &mut seen); // every sample: one warning
            }
            s.bat_emergen_thr = 0.05;
            check_failsafe(0.2, &s, &mut seen); // changed: checked again
            s.bat_crit_thr = 0.07;
            check_failsafe(0.2, &s, &mut seen); // fine now: no warning
        });
        let warns: Vec<_> = text.lines().filter(|l| l.contains(" WARN ")).collect();
        assert_eq!(warns.len(), 2, "{text}");
        assert!(
            warns[0].contains("planner.min_soc 0.2 is not above vehicle 2's BAT_CRIT_THR 0.25"),
            "{text}"
        );
        assert_eq!(seen[&2], [Some(0.07), Some(0.05)]);
    }
}
