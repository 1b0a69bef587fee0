//! `<state_dir>/signing-timestamp`: the MAVLink signing timestamp reserved
//! ahead of every one the bridge has signed with, so that a restarted
//! bridge never signs with an older one, even after a crash and with the
//! system clock gone back (a receiver would drop its frames as replays,
//! and a replayed old frame of ours must never look new).

use std::fs::{self, File};
use std::io;
use std::path::{Path, PathBuf};

use droneport_mav::signing::TimestampLease;

/// The file name inside the state directory.
pub const TIMESTAMP_FILE: &str = "signing-timestamp";
const TEMP_NAME: &str = "signing-timestamp.tmp";

/// Why the signing timestamp could not be read or kept.
#[derive(Debug, thiserror::Error)]
pub enum TimestampError {
    /// The state directory could not be created or the file read.
    #[error("{}: cannot read the signing timestamp: {source}", path.display())]
    Read { path: PathBuf, source: io::Error },
    /// The file holds no decimal timestamp.
    #[error(
        "{}: expected one decimal MAVLink signing timestamp, got {text:?}; \
         fix it (never lower it) before signing again",
        path.display()
    )]
    Corrupt { path: PathBuf, text: String },
    /// A new reservation could not be written (temp file, rename, sync).
    #[error("{}: cannot write the signing timestamp: {source}", path.display())]
    Write { path: PathBuf, source: io::Error },
}

/// The reservation on disk and its lease.
#[derive(Debug)]
pub struct TimestampFile {
    dir: PathBuf,
    path: PathBuf,
    lease: TimestampLease,
}

impl TimestampFile {
    /// Reads the reservation in `dir` (created if missing; no file: 0).
    pub fn open(dir: &Path) -> Result<TimestampFile, TimestampError> {
        let path = dir.join(TIMESTAMP_FILE);
        let read = |source| TimestampError::Read {
            path: path.clone(),
            source,
        };
        fs::create_dir_all(dir).map_err(read)?;
        let saved = match fs::read_to_string(&path) {
            Ok(text) => text
                .trim()
                .parse::<u64>()
                .map_err(|_| TimestampError::Corrupt {
                    path: path.clone(),
                    text: text.chars().take(40).collect(),
                })?,
            Err(e) if e.kind() == io::ErrorKind::NotFound => 0,
            Err(e) => return Err(read(e)),
        };
        Ok(TimestampFile {
            dir: dir.to_path_buf(),
            path,
            lease: TimestampLease::resume(saved),
        })
    }

    /// No link may sign at or below this.
    pub fn floor(&self) -> u64 {
        self.lease.floor()
    }

    /// The file holding the reservation.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// With `highest` the highest timestamp in use (at start: the clock or
    /// the floor), writes a new reservation when the lease needs one.
    pub fn keep_ahead_of(&mut self, highest: u64) -> Result<(), TimestampError> {
        let Some(reserved) = self.lease.extend(highest) else {
            return Ok(());
        };
        let write = |source| TimestampError::Write {
            path: self.path.clone(),
            source,
        };
        let temp = self.dir.join(TEMP_NAME);
        super::file::write_synced(&temp, format!("{reserved}\n").as_bytes()).map_err(write)?;
        fs::rename(&temp, &self.path).map_err(write)?;
        File::open(&self.dir)
            .and_then(|d| d.sync_all())
            .map_err(write)?;
        tracing::debug!(reserved, "signing timestamp reserved");
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn saved(dir: &Path) -> u64 {
        fs::read_to_string(dir.join(TIMESTAMP_FILE))
            .unwrap()
            .trim()
            .parse()
            .unwrap()
    }

    #[test]
    fn the_reservation_survives_a_restart_and_only_rises() {
        let dir = tempfile::tempdir().unwrap();
        let mut f = TimestampFile::open(dir.path()).unwrap();
        assert_eq!(f.floor(), 0, "no file yet");
        f.keep_ahead_of(1_000).unwrap();
        let first = saved(dir.path());
        assert_eq!(first, 1_000 + TimestampLease::RESERVE);
        f.keep_ahead_of(1_001).unwrap();
        assert_eq!(saved(dir.path()), first, "well within: not written");
        // Restart: the floor is the reservation, whatever the clock says.
        let mut again = TimestampFile::open(dir.path()).unwrap();
        assert_eq!(again.floor(), first);
        again.keep_ahead_of(again.floor().max(5)).unwrap();
        assert!(saved(dir.path()) > first);
        assert!(!dir.path().join(TEMP_NAME).exists());
    }

    #[test]
    fn a_corrupt_file_is_an_error_naming_it() {
        let dir = tempfile::tempdir().unwrap();
        fs::write(dir.path().join(TIMESTAMP_FILE), "soon\n").unwrap();
        let e = TimestampFile::open(dir.path()).unwrap_err().to_string();
        assert!(
            e.contains(TIMESTAMP_FILE) && e.contains("\"soon\\n\""),
            "{e}"
        );
    }
}
