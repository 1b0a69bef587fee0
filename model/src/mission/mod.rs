//! Mission files as planning tools save them: QGC WPL 110 text and
//! QGroundControl `.plan` JSON, both turned into MAVLink-shaped
//! [`MissionItem`]s so the planner never sees the file format.

pub use shared_types::MissionItem;

pub mod qgc_plan;
pub mod wpl;

use std::path::{Path, PathBuf};

/// Which text format a mission file is in.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MissionFormat {
    /// QGC WPL 110 text (`.waypoints`, `.txt`, ...).
    Wpl,
    /// QGroundControl `.plan` JSON.
    QgcPlan,
}

impl MissionFormat {
    /// Guesses from the extension because neither format has a reliable
    /// magic number before parsing: `.plan` (any case) is JSON, anything
    /// else is treated as WPL, the format vehicles export.
    pub fn from_path(path: &Path) -> MissionFormat {
        match path.extension().and_then(|e| e.to_str()) {
            Some(ext) if ext.eq_ignore_ascii_case("plan") => MissionFormat::QgcPlan,
            _ => MissionFormat::Wpl,
        }
    }
}

/// A parsed mission file.
#[derive(Debug, Clone, PartialEq)]
pub struct Mission {
    /// Items numbered as the vehicle would number them.
    pub items: Vec<MissionItem>,
    /// `[lat, lon, alt]` from a `.plan` file's `plannedHomePosition`; `None`
    /// for WPL, which does not say which item (if any) is home.
    pub home: Option<[f64; 3]>,
    /// The format the text was parsed as.
    pub format: MissionFormat,
}

/// Parses mission text in the given format.
pub fn parse_mission(text: &str, format: MissionFormat) -> Result<Mission, MissionError> {
    match format {
        MissionFormat::Wpl => Ok(Mission {
            items: wpl::parse_wpl(text)?,
            home: None,
            format,
        }),
        MissionFormat::QgcPlan => {
            let plan = qgc_plan::parse_plan(text)?;
            Ok(Mission {
                items: plan.items,
                home: plan.home,
                format,
            })
        }
    }
}

/// Reads and parses; errors carry the path.
pub fn load_mission(path: &Path) -> Result<Mission, MissionFileError> {
    let text = std::fs::read_to_string(path).map_err(|source| MissionFileError::Read {
        path: path.to_path_buf(),
        source,
    })?;
    parse_mission(&text, MissionFormat::from_path(path)).map_err(|source| MissionFileError::Parse {
        path: path.to_path_buf(),
        source,
    })
}

/// Why mission text could not be turned into items. Line and field numbers
/// are 1-based, JSON locations are written as paths like
/// `mission.items[3].params`, so a user can find the spot in an editor.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MissionError {
    /// The WPL text has no header line at all.
    #[error("empty file: expected the header \"QGC WPL 110\" on line 1")]
    Empty,
    /// The first WPL line is not the QGC WPL 110 header.
    #[error("line 1: expected the header \"QGC WPL 110\", got {found:?}")]
    BadHeader { found: String },
    /// A WPL item line does not have the 12 fields of the format.
    #[error("line {line}: expected 12 fields, got {got}")]
    FieldCount { line: usize, got: usize },
    /// A WPL param field is not a float.
    #[error("line {line}, field {field} ({name}): expected a number, got {value:?}")]
    NotANumber {
        line: usize,
        field: usize,
        name: &'static str,
        value: String,
    },
    /// A WPL integer field is not an integer or does not fit its MAVLink type.
    #[error("line {line}, field {field} ({name}): expected an integer in 0..={max}, got {value:?}")]
    BadInteger {
        line: usize,
        field: usize,
        name: &'static str,
        max: u64,
        value: String,
    },
    /// A WPL flag field (current, autocontinue) is not 0 or 1.
    #[error("line {line}, field {field} ({name}): expected 0 or 1, got {value:?}")]
    BadFlag {
        line: usize,
        field: usize,
        name: &'static str,
        value: String,
    },
    /// WPL seqs must be strictly increasing, as the vehicle numbers them.
    #[error("line {line}: seq {seq} is not greater than the previous seq {previous}")]
    SeqNotIncreasing {
        line: usize,
        seq: u16,
        previous: u16,
    },
    /// The `.plan` text is not JSON.
    #[error("not valid JSON: {message}")]
    Json { message: String },
    /// The JSON is not a QGroundControl plan.
    #[error("fileType: expected \"Plan\", got {found}")]
    FileType { found: String },
    /// A required JSON key is absent.
    #[error("{path}: missing")]
    Missing { path: String },
    /// A JSON value has the wrong type or shape.
    #[error("{path}: expected {expected}")]
    WrongType {
        path: String,
        expected: &'static str,
    },
    /// A JSON integer does not fit its MAVLink type.
    #[error("{path}: expected an integer in 0..={max}, got {value}")]
    OutOfRange {
        path: String,
        max: u64,
        value: String,
    },
    /// A `params` array is not the seven MAVLink params.
    #[error("{path}: expected 7 numbers or null, got {len} values")]
    ParamsLength { path: String, len: usize },
    /// An item `type` this parser does not know.
    #[error("{path}: unknown item type {found}; expected {expected}")]
    UnknownItemType {
        path: String,
        found: String,
        expected: &'static str,
    },
    /// A complex item whose generated waypoints the `.plan` file lacks.
    #[error(
        "{complex_type} complex item at {path}: QGroundControl generates its waypoints at \
         upload time and the .plan file does not store them; export the mission from the \
         vehicle as .waypoints instead"
    )]
    UnstoredComplexItem { path: String, complex_type: String },
    /// An ArduPilot plan needs its home position because home is item 0.
    #[error(
        "mission.plannedHomePosition: missing; ArduPilot missions (firmwareType 3) use it as item 0"
    )]
    MissingHome,
    /// More items than MAVLink's 16-bit `seq` can number.
    #[error("mission has {count} items; MAVLink's 16-bit seq numbers at most 65536")]
    TooManyItems { count: usize },
}

/// A mission file that could not be loaded.
#[derive(Debug, thiserror::Error)]
pub enum MissionFileError {
    /// The file could not be read (missing, unreadable, not UTF-8).
    #[error("{}: cannot read: {source}", path.display())]
    Read {
        path: PathBuf,
        source: std::io::Error,
    },
    /// The file was read but its content is not a valid mission.
    #[error("{}: {source}", path.display())]
    Parse { path: PathBuf, source: MissionError },
}

#[cfg(test)]
mod tests {
    use super::*;

    fn shared_dir() -> PathBuf {
        std::env::var("DRONEPORT_SHARED")
            .map(PathBuf::from)
            .unwrap_or_else(|_| PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../../shared")))
    }

    #[test]
    fn format_from_extension() {
        assert_eq!(
            MissionFormat::from_path(Path::new("a/b.plan")),
            MissionFormat::QgcPlan
        );
        assert_eq!(
            MissionFormat::from_path(Path::new("B.PLAN")),
            MissionFormat::QgcPlan
        );
        assert_eq!(
            MissionFormat::from_path(Path::new("x.Plan")),
            MissionFormat::QgcPlan
        );
        assert_eq!(
            MissionFormat::from_path(Path::new("x.waypoints")),
            MissionFormat::Wpl
        );
        assert_eq!(
            MissionFormat::from_path(Path::new("x.txt")),
            MissionFormat::Wpl
        );
        assert_eq!(
            MissionFormat::from_path(Path::new("plan")),
            MissionFormat::Wpl
        );
        assert_eq!(
            MissionFormat::from_path(Path::new("x.plan.bak")),
            MissionFormat::Wpl
        );
    }

    #[test]
    fn loads_every_qgc_fixture() {
        let dir = shared_dir().join("fixtures/qgc");
        let mut seen = 0;
        for entry in std::fs::read_dir(&dir).expect("fixtures/qgc exists") {
            let path = entry.expect("dir entry").path();
            if MissionFormat::from_path(&path) != MissionFormat::QgcPlan {
                continue;
            }
            seen += 1;
            let name = path
                .file_name()
                .and_then(|n| n.to_str())
                .unwrap_or_default();
            match load_mission(&path) {
                Ok(m) => {
                    assert_ne!(name, "scan_ntis.plan");
                    assert_eq!(m.format, MissionFormat::QgcPlan);
                    assert!(!m.items.is_empty(), "{name}");
                    assert!(m.home.is_some(), "{name}");
                    for (i, item) in m.items.iter().enumerate() {
                        assert_eq!(usize::from(item.seq), i, "{name}");
                    }
                }
                Err(e) => {
                    assert_eq!(name, "scan_ntis.plan", "{e}");
                    let msg = e.to_string();
                    assert!(msg.starts_with(&path.display().to_string()), "{msg}");
                    assert!(
                        msg.contains("StructureScan complex item at mission.items[2]"),
                        "{msg}"
                    );
                    assert!(matches!(
                        e,
                        MissionFileError::Parse {
                            source: MissionError::UnstoredComplexItem { .. },
                            ..
                        }
                    ));
                }
            }
        }
        assert_eq!(seen, 5);
    }

    #[test]
    fn loads_every_park_waypoints_file() {
        let dir = shared_dir().join("scenarios/park");
        let mut seen = 0;
        for entry in std::fs::read_dir(&dir).expect("scenarios/park exists") {
            let path = entry.expect("dir entry").path();
            let name = path
                .file_name()
                .and_then(|n| n.to_str())
                .unwrap_or_default();
            if !(name.starts_with("uav") && name.ends_with(".waypoints")) {
                continue;
            }
            seen += 1;
            let m = load_mission(&path).unwrap_or_else(|e| panic!("{e}"));
            assert_eq!(m.format, MissionFormat::Wpl);
            assert_eq!(m.home, None);
            assert!(!m.items.is_empty(), "{name}");
            for (i, item) in m.items.iter().enumerate() {
                assert_eq!(usize::from(item.seq), i, "{name}");
            }
            // Line count minus the header equals the item count.
            let text = std::fs::read_to_string(&path).expect("readable");
            let lines = text.lines().filter(|l| !l.trim().is_empty()).count();
            assert_eq!(m.items.len(), lines - 1, "{name}");
        }
        assert_eq!(seen, 7);
    }

    #[test]
    fn uav1_facts() {
        let path = shared_dir().join("scenarios/park/uav1.waypoints");
        let m = load_mission(&path).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(m.items.len(), 80);
        let first = m.items[0];
        assert_eq!(first.seq, 0);
        assert!(first.current);
        assert_eq!(first.command, 530);
        assert_eq!(first.frame, 2);
        assert_eq!(first.params[0], 0.0);
        assert_eq!(first.params[1], 2.0);
        assert!(first.params[2].is_nan() && first.params[3].is_nan());
        assert!(first.params[6].is_nan());
        let takeoff = m.items[1];
        assert_eq!(takeoff.command, shared_types::MavCmd::NAV_TAKEOFF);
        assert_eq!(
            takeoff.frame,
            shared_types::MavFrame::GLOBAL_RELATIVE_ALT_INT
        );
        assert!(takeoff.params[3].is_nan());
        assert_eq!(takeoff.lat(), 49.7218265);
        assert_eq!(takeoff.lon(), 13.3645348);
        assert_eq!(takeoff.alt(), 50.0);
        let last = m.items[79];
        assert_eq!(last.seq, 79);
        assert_eq!(last.command, shared_types::MavCmd::NAV_RETURN_TO_LAUNCH);
        assert!(m.items.iter().all(|i| i.autocontinue));
        assert_eq!(m.items.iter().filter(|i| i.current).count(), 1);
    }

    #[test]
    fn load_errors_carry_the_path() {
        let missing = shared_dir().join("no/such/file.waypoints");
        let e = load_mission(&missing).expect_err("missing file");
        assert!(matches!(e, MissionFileError::Read { .. }));
        let msg = e.to_string();
        assert!(
            msg.starts_with(&format!("{}: cannot read: ", missing.display())),
            "{msg}"
        );

        let readme = shared_dir().join("fixtures/qgc/README.md");
        let e = load_mission(&readme).expect_err("README is not WPL");
        let msg = e.to_string();
        assert_eq!(
            msg,
            format!(
                "{}: line 1: expected the header \"QGC WPL 110\", got \"# QGroundControl mission plans\"",
                readme.display()
            )
        );
    }

    #[test]
    fn parse_mission_dispatches() {
        let m = parse_mission(
            "QGC WPL 110\n0\t1\t0\t16\t0\t0\t0\t0\t1\t2\t3\t1\n",
            MissionFormat::Wpl,
        )
        .expect("valid");
        assert_eq!(m.items.len(), 1);
        assert_eq!(m.format, MissionFormat::Wpl);
        let e = parse_mission("QGC WPL 110\n", MissionFormat::QgcPlan).expect_err("not JSON");
        assert!(matches!(e, MissionError::Json { .. }), "{e}");
    }
}
