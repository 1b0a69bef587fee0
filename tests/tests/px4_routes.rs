//! Routes as PX4 flies them, checked by the independent checker: seeded
//! random missions with everything FORMAT.md budgets (QGroundControl's
//! home row, holds, loiters, DO_CHANGE_SPEED of every kind, AMSL and
//! relative frames, RETURN_TO_LAUNCH with and without a scenario `home`,
//! items after the end of the route, vertical rates) are planned by the
//! planner binary, and `check_plan.py` recomputes every reported number,
//! including each UAV's original mission time, from its own route builder.

use std::fmt::Write as _;
use std::path::Path;

use droneport_tests::{check_plan, planner};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use shared_types::{PlanFile, PlanStatus};

const ORIGIN: [f64; 3] = [49.7206839, 13.3680989, 310.0];

/// `[lat, lon]` of a point `east`, `north` metres from the origin.
fn geo(east: f64, north: f64) -> [f64; 2] {
    let lat = ORIGIN[0] + north / 111_320.0;
    let lon = ORIGIN[1] + east / (111_320.0 * ORIGIN[0].to_radians().cos());
    [lat, lon]
}

struct Wpl {
    text: String,
    seq: u16,
}

impl Wpl {
    fn new() -> Wpl {
        Wpl {
            text: "QGC WPL 110\n".into(),
            seq: 0,
        }
    }

    fn row(&mut self, current: u8, frame: u8, cmd: u16, p: [f64; 4], pos: [f64; 3]) {
        let f = |v: f64| {
            if v.is_nan() {
                "nan".to_string()
            } else {
                format!("{v}")
            }
        };
        writeln!(
            self.text,
            "{}\t{current}\t{frame}\t{cmd}\t{}\t{}\t{}\t{}\t{}\t{}\t{}\t1",
            self.seq,
            f(p[0]),
            f(p[1]),
            f(p[2]),
            f(p[3]),
            f(pos[0]),
            f(pos[1]),
            f(pos[2])
        )
        .unwrap();
        self.seq += 1;
    }
}

/// A random survey-like mission around `(cx, cy)`, in WPL text, with the
/// last seq.
fn mission(rng: &mut ChaCha8Rng, cx: f64, cy: f64, home_row: bool) -> (String, u16) {
    let mut w = Wpl::new();
    let [hlat, hlon] = geo(cx, cy);
    if home_row {
        w.row(1, 0, 16, [0.0; 4], [hlat, hlon, ORIGIN[2]]);
    }
    w.row(0, 2, 530, [0.0, 2.0, f64::NAN, f64::NAN], [f64::NAN; 3]);
    let alt = rng.random_range(20..=60) as f64;
    w.row(0, 3, 22, [0.0, 0.0, 0.0, f64::NAN], [hlat, hlon, alt]);
    let legs = rng.random_range(6..=14);
    let (mut x, mut y) = (cx, cy);
    for _ in 0..legs {
        x = (x + rng.random_range(-300.0..300.0)).clamp(-600.0, 600.0);
        y = (y + rng.random_range(-300.0..300.0)).clamp(-600.0, 600.0);
        let [lat, lon] = geo(x, y);
        let z = alt + rng.random_range(-10..=10) as f64;
        match rng.random_range(0..12) {
            0 => w.row(
                0,
                3,
                19,
                [rng.random_range(5.0..40.0), 0.0, 0.0, 0.0],
                [lat, lon, z],
            ),
            1 => w.row(
                0,
                3,
                18,
                [2.0, 0.0, rng.random_range(-30.0..30.0), 0.0],
                [lat, lon, z],
            ),
            2 => w.row(0, 0, 16, [0.0; 4], [lat, lon, ORIGIN[2] + z]), // AMSL
            3 => w.row(
                0,
                3,
                16,
                [rng.random_range(1.0..20.0), 0.0, 0.0, f64::NAN],
                [lat, lon, z],
            ),
            4 => {
                let kind = [0.0, 1.0, 2.0, 3.0, f64::NAN][rng.random_range(0..5)];
                let value =
                    [rng.random_range(2.0..9.0), -1.0, -2.0, 0.0, f64::NAN][rng.random_range(0..5)];
                w.row(0, 2, 178, [kind, value, -1.0, 0.0], [0.0; 3]);
                w.row(0, 3, 16, [0.0, 0.0, 0.0, f64::NAN], [lat, lon, z]);
            }
            5 => {
                w.row(0, 2, 206, [25.0, 0.0, 1.0, 0.0], [0.0; 3]); // camera: no route point
                w.row(0, 3, 16, [0.0, 0.0, 0.0, f64::NAN], [lat, lon, z]);
            }
            6 => w.row(0, 2, 16, [0.0; 4], [0.0, 0.0, 0.0]), // no position: skipped
            _ => w.row(0, 3, 16, [0.0, 0.0, 0.0, f64::NAN], [lat, lon, z]),
        }
    }
    match rng.random_range(0..6) {
        0 => w.row(0, 3, 21, [0.0; 4], [hlat, hlon, 0.0]),
        1 => w.row(0, 3, 17, [0.0; 4], [hlat, hlon, alt]), // loiter forever: the end
        _ => w.row(0, 2, 20, [0.0; 4], [0.0; 3]),
    }
    if rng.random_bool(0.3) {
        // PX4 flies nothing after RTL or NAV_LOITER_UNLIM.
        let [lat, lon] = geo(x + 500.0, y);
        w.row(0, 3, 16, [0.0; 4], [lat, lon, alt]);
    }
    let last = w.seq - 1;
    (w.text, last)
}

fn scenario(rng: &mut ChaCha8Rng, dir: &Path, seed: u64) -> String {
    let mut s = format!(
        "name = \"px4-route-{seed}\"\nframe = \"geodetic\"\norigin = {ORIGIN:?}\n\
         [planner]\nmin_soc = 0.2\nsafety_margin_s = {}\n",
        rng.random_range(0..=60)
    );
    for i in 0..rng.random_range(1..=3u8) {
        let (cx, cy) = (
            rng.random_range(-400.0..400.0),
            rng.random_range(-400.0..400.0),
        );
        let home_row = rng.random_bool(0.6);
        let (text, last) = mission(rng, cx, cy, home_row);
        let file = format!("uav{i}.waypoints");
        std::fs::write(dir.join(&file), text).unwrap();
        let [lat, lon] = geo(cx, cy);
        let current = if rng.random_bool(0.2) {
            rng.random_range(0..=last / 2)
        } else {
            0
        };
        write!(
            s,
            "[[uav]]\nid = {}\nspeed_mps = {}\nmax_flight_time_s = {}\nsoc = {}\n\
             position = [{lat}, {lon}, 0.0]\nmission = \"{file}\"\nmission_current = {current}\n",
            i + 1,
            rng.random_range(3.0..8.0),
            rng.random_range(500.0..1200.0),
            rng.random_range(0.6..1.0)
        )
        .unwrap();
        if rng.random_bool(0.6) {
            writeln!(
                s,
                "climb_mps = {}\ndescent_mps = {}",
                rng.random_range(1.0..3.0),
                rng.random_range(0.7..1.5)
            )
            .unwrap();
        }
        if rng.random_bool(0.3) {
            let [hl, ho] = geo(cx + 30.0, cy - 20.0);
            writeln!(s, "home = [{hl}, {ho}, 5.0]").unwrap();
        }
        if rng.random_bool(0.3) {
            writeln!(s, "rtl_return_alt_m = {}", rng.random_range(0..=100)).unwrap();
        }
    }
    for j in 0..rng.random_range(1..=3u8) {
        let [lat, lon] = geo(
            rng.random_range(-300.0..300.0),
            rng.random_range(-300.0..300.0),
        );
        write!(
            s,
            "[[station]]\nid = {}\nposition = [{lat}, {lon}, {}]\nbatteries = {}\nswap_time_s = {}\n",
            201 + j,
            rng.random_range(0..=3) as f64,
            rng.random_range(2..=5),
            rng.random_range(0..=90)
        )
        .unwrap();
    }
    s
}

#[test]
fn random_px4_missions_plan_as_the_independent_checker_recomputes() {
    let (mut optimal, mut with_swaps, mut infeasible, mut confirmed) = (0, 0, 0, 0);
    let seeds = 40;
    for seed in 0..seeds {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("s.toml");
        std::fs::write(&path, scenario(&mut rng, dir.path(), seed)).unwrap();
        let out = dir.path().join("plan.json");
        let run = planner(&[
            "plan".as_ref(),
            path.as_os_str(),
            "-o".as_ref(),
            out.as_os_str(),
        ]);
        let stderr = String::from_utf8_lossy(&run.stderr);
        let code = run.status.code();
        assert!(
            code == Some(0) || code == Some(1),
            "seed {seed}: {code:?} {stderr}"
        );
        let plan: PlanFile = serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
        let (check, report) = check_plan(&path, &out);
        let keep = || {
            let kept = std::env::temp_dir().join(format!("px4-route-{seed}"));
            let _ = std::fs::remove_dir_all(&kept);
            let _ = std::process::Command::new("cp")
                .arg("-r")
                .arg(dir.path())
                .arg(&kept)
                .status();
            kept
        };
        match plan.status {
            PlanStatus::Optimal => {
                optimal += 1;
                with_swaps += usize::from(!plan.swaps.is_empty());
                assert_eq!(
                    check,
                    0,
                    "seed {seed} (kept in {}):\n{report}",
                    keep().display()
                );
            }
            PlanStatus::Infeasible => {
                // The checker refuses the verdict when the plan without
                // swaps is feasible, and says whether it can prove it.
                infeasible += 1;
                confirmed += usize::from(report.contains("infeasibility confirmed"));
                assert!(plan.reason.is_some(), "seed {seed}");
                assert_eq!(
                    check,
                    0,
                    "seed {seed} (kept in {}):\n{report}",
                    keep().display()
                );
            }
            other => panic!("seed {seed}: status {other:?} ({})", keep().display()),
        }
    }
    eprintln!(
        "{seeds} seeds: {optimal} optimal ({with_swaps} with swaps), {infeasible} infeasible \
         ({confirmed} confirmed by the checker)"
    );
    assert!(
        with_swaps * 2 >= seeds as usize,
        "{with_swaps} of {seeds} with swaps"
    );
}
