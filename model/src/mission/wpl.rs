//! QGC WPL 110 text: the format QGroundControl, MAVProxy and Mission Planner
//! export from a vehicle, one MAVLink item per line.

use std::fmt::Write as _;

use crate::mission::{MissionError, MissionItem};

/// The only header this format version has.
const HEADER: &str = "QGC WPL 110";

/// Field names in line order, for error messages.
const FIELD_NAMES: [&str; 12] = [
    "seq",
    "current",
    "frame",
    "command",
    "param1",
    "param2",
    "param3",
    "param4",
    "param5",
    "param6",
    "param7",
    "autocontinue",
];

/// Parses QGC WPL 110 text. Fields may be separated by any whitespace because
/// hand-edited files often mix tabs and spaces; blank lines are skipped.
pub fn parse_wpl(text: &str) -> Result<Vec<MissionItem>, MissionError> {
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    if text.trim().is_empty() {
        return Err(MissionError::Empty);
    }
    let mut lines = text.lines().enumerate();
    let header = lines
        .next()
        .map(|(_, line)| line.trim())
        .unwrap_or_default();
    if header != HEADER {
        return Err(MissionError::BadHeader {
            found: shorten(header),
        });
    }
    let mut items: Vec<MissionItem> = Vec::new();
    for (index, line) in lines {
        let line_no = index + 1;
        if line.trim().is_empty() {
            continue;
        }
        let fields: Vec<&str> = line.split_whitespace().collect();
        let Ok(fields) = <[&str; 12]>::try_from(fields.as_slice()) else {
            return Err(MissionError::FieldCount {
                line: line_no,
                got: fields.len(),
            });
        };
        let item = parse_item(line_no, &fields)?;
        if let Some(prev) = items.last()
            && item.seq <= prev.seq
        {
            return Err(MissionError::SeqNotIncreasing {
                line: line_no,
                seq: item.seq,
                previous: prev.seq,
            });
        }
        items.push(item);
    }
    Ok(items)
}

fn parse_item(line: usize, fields: &[&str; 12]) -> Result<MissionItem, MissionError> {
    let int = |i: usize, max: u64| -> Result<u64, MissionError> {
        match fields[i].parse::<u64>() {
            Ok(v) if v <= max => Ok(v),
            _ => Err(MissionError::BadInteger {
                line,
                field: i + 1,
                name: FIELD_NAMES[i],
                max,
                value: fields[i].to_string(),
            }),
        }
    };
    let flag = |i: usize| -> Result<bool, MissionError> {
        match fields[i] {
            "0" => Ok(false),
            "1" => Ok(true),
            other => Err(MissionError::BadFlag {
                line,
                field: i + 1,
                name: FIELD_NAMES[i],
                value: other.to_string(),
            }),
        }
    };
    // Checked in field order so the first bad field is the one reported. The
    // range checks make the conversions lossless; the fallbacks are
    // unreachable but keep the code free of panics.
    let seq = u16::try_from(int(0, u64::from(u16::MAX))?).unwrap_or(u16::MAX);
    let current = flag(1)?;
    let frame = u8::try_from(int(2, u64::from(u8::MAX))?).unwrap_or(u8::MAX);
    let command = u16::try_from(int(3, u64::from(u16::MAX))?).unwrap_or(u16::MAX);
    let mut params = [0.0; 7];
    for (k, param) in params.iter_mut().enumerate() {
        let i = 4 + k;
        *param = parse_float(fields[i]).ok_or_else(|| MissionError::NotANumber {
            line,
            field: i + 1,
            name: FIELD_NAMES[i],
            value: fields[i].to_string(),
        })?;
    }
    Ok(MissionItem {
        seq,
        current,
        frame,
        command,
        params,
        autocontinue: flag(11)?,
    })
}

/// Keeps the message readable when the file is something else entirely,
/// such as one-line JSON.
fn shorten(s: &str) -> String {
    const MAX_CHARS: usize = 40;
    if s.chars().count() <= MAX_CHARS {
        s.to_string()
    } else {
        let mut out: String = s.chars().take(MAX_CHARS).collect();
        out.push_str("...");
        out
    }
}

/// Accepts what C `printf`/Qt writers emit for unset params, including
/// `-nan`, and normalises every NaN to one value so equality checks on bits
/// do not depend on the writer.
fn parse_float(s: &str) -> Option<f64> {
    let v: f64 = s.parse().ok()?;
    Some(if v.is_nan() { f64::NAN } else { v })
}

/// Writes QGC WPL 110 text, tab separated. `{}` on `f64` prints the shortest
/// text that parses back to the same value, so files round-trip exactly.
pub fn write_wpl(items: &[MissionItem]) -> String {
    let mut out = String::with_capacity(32 + items.len() * 80);
    out.push_str(HEADER);
    out.push('\n');
    for item in items {
        // Writing to a String cannot fail.
        let _ = write!(
            out,
            "{}\t{}\t{}\t{}",
            item.seq,
            u8::from(item.current),
            item.frame,
            item.command
        );
        for p in item.params {
            if p.is_nan() {
                out.push_str("\tnan");
            } else {
                let _ = write!(out, "\t{p}");
            }
        }
        let _ = writeln!(out, "\t{}", u8::from(item.autocontinue));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    const GOOD_LINE: &str = "0\t1\t0\t16\t0\t0\t0\t0\t49.5\t13.25\t300\t1";

    fn err(text: &str) -> String {
        match parse_wpl(text) {
            Ok(items) => panic!("expected an error, got {items:?}"),
            Err(e) => e.to_string(),
        }
    }

    #[test]
    fn parses_a_line() {
        let items = parse_wpl(&format!("QGC WPL 110\n{GOOD_LINE}\n")).expect("valid");
        assert_eq!(
            items,
            vec![MissionItem {
                seq: 0,
                current: true,
                frame: 0,
                command: 16,
                params: [0.0, 0.0, 0.0, 0.0, 49.5, 13.25, 300.0],
                autocontinue: true,
            }]
        );
    }

    #[test]
    fn header_only_is_an_empty_mission() {
        assert_eq!(parse_wpl("QGC WPL 110\n"), Ok(vec![]));
        assert_eq!(parse_wpl("QGC WPL 110"), Ok(vec![]));
    }

    #[test]
    fn empty_file() {
        assert_eq!(parse_wpl(""), Err(MissionError::Empty));
        assert_eq!(parse_wpl("\u{feff}"), Err(MissionError::Empty));
        assert_eq!(parse_wpl(" \r\n\t\n"), Err(MissionError::Empty));
        assert!(err("").contains("empty file"));
    }

    #[test]
    fn wrong_header() {
        assert_eq!(
            err("QGC WPL 120\n"),
            "line 1: expected the header \"QGC WPL 110\", got \"QGC WPL 120\""
        );
        assert!(err(&format!("{GOOD_LINE}\n")).starts_with("line 1: expected the header"));
        assert_eq!(
            err("\nQGC WPL 110\n"),
            "line 1: expected the header \"QGC WPL 110\", got \"\""
        );
        let json = format!(
            "{{\"fileType\": \"Plan\", \"mission\": {}}}",
            "x".repeat(100)
        );
        let msg = err(&json);
        assert!(
            msg.starts_with("line 1: expected the header \"QGC WPL 110\", got \"{\\\"fileType"),
            "{msg}"
        );
        assert!(msg.ends_with("xxx...\""), "{msg}");
        assert!(msg.len() < 120, "{msg}");
    }

    #[test]
    fn wrong_field_count() {
        let line11 = "0\t1\t0\t16\t0\t0\t0\t0\t49.5\t13.25\t300";
        assert_eq!(
            err(&format!("QGC WPL 110\n{GOOD_LINE}\n\n{line11}\n")),
            "line 4: expected 12 fields, got 11"
        );
        assert_eq!(
            err(&format!("QGC WPL 110\n{GOOD_LINE}\t7\n")),
            "line 2: expected 12 fields, got 13"
        );
    }

    #[test]
    fn non_number_field() {
        let line = "0\t1\t0\t16\tabc\t0\t0\t0\t49.5\t13.25\t300\t1";
        assert_eq!(
            err(&format!("QGC WPL 110\n\n{line}\n")),
            "line 3, field 5 (param1): expected a number, got \"abc\""
        );
        let line = "0\t1\t0\twp\t0\t0\t0\t0\t49.5\t13.25\t300\t1";
        assert_eq!(
            err(&format!("QGC WPL 110\n{line}\n")),
            "line 2, field 4 (command): expected an integer in 0..=65535, got \"wp\""
        );
        let line = "0\t1\t0\t16\t0\t0\t0\t0\t49,5\t13.25\t300\t1";
        assert_eq!(
            err(&format!("QGC WPL 110\n{line}\n")),
            "line 2, field 9 (param5): expected a number, got \"49,5\""
        );
    }

    #[test]
    fn seq_not_increasing() {
        let text = "QGC WPL 110\n\
                    0\t1\t0\t16\t0\t0\t0\t0\t1\t2\t3\t1\n\
                    1\t0\t0\t16\t0\t0\t0\t0\t1\t2\t3\t1\n\
                    1\t0\t0\t16\t0\t0\t0\t0\t1\t2\t3\t1\n";
        assert_eq!(
            err(text),
            "line 4: seq 1 is not greater than the previous seq 1"
        );
        let text = "QGC WPL 110\n\
                    5\t1\t0\t16\t0\t0\t0\t0\t1\t2\t3\t1\n\
                    2\t0\t0\t16\t0\t0\t0\t0\t1\t2\t3\t1\n";
        assert_eq!(
            parse_wpl(text),
            Err(MissionError::SeqNotIncreasing {
                line: 3,
                seq: 2,
                previous: 5
            })
        );
    }

    #[test]
    fn gaps_in_seq_are_allowed() {
        let text = "QGC WPL 110\n\
                    0\t1\t0\t16\t0\t0\t0\t0\t1\t2\t3\t1\n\
                    7\t0\t0\t16\t0\t0\t0\t0\t1\t2\t3\t1\n";
        let items = parse_wpl(text).expect("valid");
        assert_eq!(items[1].seq, 7);
    }

    #[test]
    fn integer_ranges() {
        let text = "QGC WPL 110\n65536\t0\t0\t16\t0\t0\t0\t0\t1\t2\t3\t1\n";
        assert_eq!(
            err(text),
            "line 2, field 1 (seq): expected an integer in 0..=65535, got \"65536\""
        );
        let text = "QGC WPL 110\n65535\t0\t0\t16\t0\t0\t0\t0\t1\t2\t3\t1\n";
        assert_eq!(parse_wpl(text).expect("valid")[0].seq, 65535);
        let text = "QGC WPL 110\n-1\t0\t0\t16\t0\t0\t0\t0\t1\t2\t3\t1\n";
        assert!(err(text).starts_with("line 2, field 1 (seq): expected an integer"));
        let text = "QGC WPL 110\n0\t0\t256\t16\t0\t0\t0\t0\t1\t2\t3\t1\n";
        assert_eq!(
            err(text),
            "line 2, field 3 (frame): expected an integer in 0..=255, got \"256\""
        );
        let text = "QGC WPL 110\n0\t0\t0\t65536\t0\t0\t0\t0\t1\t2\t3\t1\n";
        assert!(err(text).contains("field 4 (command)"));
        let text = "QGC WPL 110\n0\t0\t0\t1.5\t0\t0\t0\t0\t1\t2\t3\t1\n";
        assert!(err(text).contains("field 4 (command): expected an integer"));
    }

    #[test]
    fn first_bad_field_is_reported() {
        let text = "QGC WPL 110\nx\t0\t0\t16\ty\t0\t0\t0\t1\t2\t3\tz\n";
        assert!(err(text).starts_with("line 2, field 1 (seq)"));
    }

    #[test]
    fn flags_must_be_0_or_1() {
        let text = "QGC WPL 110\n0\t2\t0\t16\t0\t0\t0\t0\t1\t2\t3\t1\n";
        assert_eq!(
            err(text),
            "line 2, field 2 (current): expected 0 or 1, got \"2\""
        );
        let text = "QGC WPL 110\n0\t0\t0\t16\t0\t0\t0\t0\t1\t2\t3\ttrue\n";
        assert_eq!(
            err(text),
            "line 2, field 12 (autocontinue): expected 0 or 1, got \"true\""
        );
    }

    #[test]
    fn spaces_instead_of_tabs() {
        let spaced = "QGC WPL 110\n0 1 0 16   0 0 0 0  49.5 \t 13.25 300 1   \n";
        let tabbed = format!("QGC WPL 110\n{GOOD_LINE}\n");
        assert_eq!(parse_wpl(spaced), parse_wpl(&tabbed));
        assert_eq!(parse_wpl(spaced).expect("valid").len(), 1);
    }

    #[test]
    fn crlf_and_bom() {
        let unix = format!(
            "QGC WPL 110\n{GOOD_LINE}\n{}\n",
            GOOD_LINE
                .replacen('0', "1", 1)
                .replacen("\t1\t", "\t0\t", 1)
        );
        let dos = unix.replace('\n', "\r\n");
        let bom = format!("\u{feff}{dos}");
        let expected = parse_wpl(&unix).expect("valid");
        assert_eq!(expected.len(), 2);
        assert_eq!(parse_wpl(&dos), Ok(expected.clone()));
        assert_eq!(parse_wpl(&bom), Ok(expected.clone()));
        assert_eq!(
            parse_wpl(&format!("\u{feff}QGC WPL 110  \t\r\n{GOOD_LINE}")).map(|v| v.len()),
            Ok(1)
        );
    }

    #[test]
    fn nan_spellings() {
        let text = "QGC WPL 110\n0\t0\t2\t530\tnan\tNaN\t-nan\tinf\t-inf\tNAN\t+nan\t1\n";
        let items = parse_wpl(text).expect("valid");
        let p = items[0].params;
        assert!(p[0].is_nan() && p[1].is_nan() && p[2].is_nan());
        assert!(p[5].is_nan() && p[6].is_nan());
        // Every NaN is the same NaN, whatever sign the file wrote.
        assert_eq!(p[2].to_bits(), f64::NAN.to_bits());
        assert_eq!(p[3], f64::INFINITY);
        assert_eq!(p[4], f64::NEG_INFINITY);
    }

    #[test]
    fn write_format() {
        let items = [MissionItem {
            seq: 3,
            current: false,
            frame: 6,
            command: 16,
            params: [0.0, 1.5, -2.0, f64::NAN, 49.7218265, 13.3645348, 50.0],
            autocontinue: true,
        }];
        assert_eq!(
            write_wpl(&items),
            "QGC WPL 110\n3\t0\t6\t16\t0\t1.5\t-2\tnan\t49.7218265\t13.3645348\t50\t1\n"
        );
        assert_eq!(write_wpl(&[]), "QGC WPL 110\n");
    }

    #[test]
    fn round_trip() {
        let items = vec![
            MissionItem {
                seq: 0,
                current: true,
                frame: 2,
                command: 530,
                params: [0.0, 2.0, f64::NAN, f64::NAN, f64::NAN, f64::NAN, f64::NAN],
                autocontinue: true,
            },
            MissionItem {
                seq: 1,
                current: false,
                frame: 6,
                command: 22,
                params: [
                    0.1 + 0.2,
                    -0.0,
                    f64::INFINITY,
                    f64::NEG_INFINITY,
                    49.726722059243656,
                    13.350702643878407,
                    f64::MIN_POSITIVE,
                ],
                autocontinue: false,
            },
            MissionItem {
                seq: 65535,
                current: false,
                frame: 255,
                command: 65535,
                params: [
                    1e300,
                    -1e-300,
                    f64::MAX,
                    f64::MIN,
                    5e-324,
                    1.0 / 3.0,
                    std::f64::consts::PI,
                ],
                autocontinue: true,
            },
        ];
        let text = write_wpl(&items);
        let back = parse_wpl(&text).expect("written text parses");
        assert!(shared_types::same_mission(&items, &back), "{text}");
    }

    #[test]
    fn park_files_round_trip() {
        let dir = std::env::var("DRONEPORT_SHARED")
            .map(std::path::PathBuf::from)
            .unwrap_or_else(|_| {
                std::path::PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../../shared"))
            })
            .join("scenarios/park");
        for n in 1..=7 {
            let path = dir.join(format!("uav{n}.waypoints"));
            let text = std::fs::read_to_string(&path).expect("park file readable");
            let items = parse_wpl(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
            assert!(items.iter().any(|i| i.params.iter().any(|p| p.is_nan())));
            let back = parse_wpl(&write_wpl(&items)).expect("written text parses");
            assert!(
                shared_types::same_mission(&items, &back),
                "{}",
                path.display()
            );
        }
    }
}
