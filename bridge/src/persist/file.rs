//! The state file on disk: `<state_dir>/bridge-state.json`, replaced
//! atomically (temp file in the same directory, fsync, rename over the
//! old one, fsync the directory), so a crash at any moment leaves either
//! the old record or the new one, never a torn file.

use std::fs::{self, File, OpenOptions};
use std::io::{self, Write};
use std::path::{Path, PathBuf};

use super::record::{BridgeRecord, FORMAT_VERSION};

/// The file name inside the state directory.
pub const FILE_NAME: &str = "bridge-state.json";
/// The temp file a save writes before renaming it over [`FILE_NAME`].
pub const TEMP_NAME: &str = "bridge-state.json.tmp";

/// Why the state could not be read at start-up.
#[derive(Debug, thiserror::Error)]
pub enum LoadError {
    /// The state directory does not exist and could not be created.
    #[error("{}: cannot create the bridge state directory: {source}", dir.display())]
    CreateDir { dir: PathBuf, source: io::Error },
    /// The file exists but could not be read.
    #[error("{}: cannot read the bridge state: {source}", path.display())]
    Read { path: PathBuf, source: io::Error },
    /// Not JSON, or not the record's shape (serde_json's line and column).
    #[error("{}:{line}:{column}: corrupt bridge state: {message}", path.display())]
    Corrupt {
        path: PathBuf,
        line: usize,
        column: usize,
        message: String,
    },
    /// Written by another version of the bridge (or no `format_version`).
    #[error(
        "{}: bridge state of format_version {}, this bridge reads {expected}; move the file away to start without it",
        path.display(),
        found.map_or("(none)".to_string(), |v| v.to_string())
    )]
    Version {
        path: PathBuf,
        found: Option<u64>,
        expected: u32,
    },
}

/// Why the state could not be written.
#[derive(Debug, thiserror::Error)]
pub enum SaveError {
    /// The record could not be encoded (a float JSON cannot carry, e.g.).
    #[error("{}: cannot encode the bridge state: {source}", path.display())]
    Encode {
        path: PathBuf,
        source: serde_json::Error,
    },
    /// Creating, writing or syncing the temp file failed; the old file is untouched.
    #[error("{}: cannot write the bridge state: {source}", path.display())]
    Write { path: PathBuf, source: io::Error },
    /// Renaming the temp file over the old one failed; the old file is untouched.
    #[error("{} -> {}: cannot replace the bridge state: {source}", from.display(), to.display())]
    Rename {
        from: PathBuf,
        to: PathBuf,
        source: io::Error,
    },
    /// The new file is in place but the directory entry may not be on disk yet.
    #[error("{}: cannot sync the bridge state directory: {source}", dir.display())]
    SyncDir { dir: PathBuf, source: io::Error },
}

/// The bridge's state file.
#[derive(Debug, Clone)]
pub struct StateFile {
    dir: PathBuf,
    path: PathBuf,
    temp: PathBuf,
}

impl StateFile {
    /// Opens the state in `dir` (created if missing) and reads the record
    /// there; `None` when there is none yet. A temp file a crashed save
    /// left behind is removed, never read.
    pub fn open(dir: &Path) -> Result<(StateFile, Option<BridgeRecord>), LoadError> {
        fs::create_dir_all(dir).map_err(|source| LoadError::CreateDir {
            dir: dir.to_path_buf(),
            source,
        })?;
        let file = StateFile {
            dir: dir.to_path_buf(),
            path: dir.join(FILE_NAME),
            temp: dir.join(TEMP_NAME),
        };
        if file.temp.exists() {
            tracing::warn!(path = %file.temp.display(), "removing the temp file of an unfinished save");
            if let Err(e) = fs::remove_file(&file.temp) {
                tracing::warn!(path = %file.temp.display(), "cannot remove: {e}");
            }
        }
        let text = match fs::read_to_string(&file.path) {
            Ok(t) => t,
            Err(e) if e.kind() == io::ErrorKind::NotFound => return Ok((file, None)),
            Err(source) => {
                return Err(LoadError::Read {
                    path: file.path.clone(),
                    source,
                });
            }
        };
        let record = parse(&file.path, &text)?;
        Ok((file, Some(record)))
    }

    /// The file the record is kept in.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Replaces the record on disk atomically: on any error the previous
    /// file is still there, whole.
    pub fn save(&self, record: &BridgeRecord) -> Result<(), SaveError> {
        let bytes = serde_json::to_vec_pretty(record).map_err(|source| SaveError::Encode {
            path: self.path.clone(),
            source,
        })?;
        if let Err(source) = write_synced(&self.temp, &bytes) {
            // Best effort: a temp file left here is removed at the next open.
            let _ = fs::remove_file(&self.temp);
            return Err(SaveError::Write {
                path: self.temp.clone(),
                source,
            });
        }
        fs::rename(&self.temp, &self.path).map_err(|source| SaveError::Rename {
            from: self.temp.clone(),
            to: self.path.clone(),
            source,
        })?;
        File::open(&self.dir)
            .and_then(|d| d.sync_all())
            .map_err(|source| SaveError::SyncDir {
                dir: self.dir.clone(),
                source,
            })
    }
}

pub(super) fn write_synced(path: &Path, bytes: &[u8]) -> io::Result<()> {
    let mut f = OpenOptions::new()
        .write(true)
        .create(true)
        .truncate(true)
        .open(path)?;
    f.write_all(bytes)?;
    f.sync_all()
}

/// Parses state-file text (`path` for messages only). The version is
/// checked before the shape, so a newer bridge's file is
/// reported as such, not as "unknown field".
pub fn parse(path: &Path, text: &str) -> Result<BridgeRecord, LoadError> {
    let corrupt = |e: serde_json::Error| LoadError::Corrupt {
        path: path.to_path_buf(),
        line: e.line(),
        column: e.column(),
        message: {
            let m = e.to_string();
            let at = format!(" at line {} column {}", e.line(), e.column());
            m.strip_suffix(&at).map(str::to_string).unwrap_or(m)
        },
    };
    let value: serde_json::Value = serde_json::from_str(text).map_err(corrupt)?;
    let found = value.get("format_version").and_then(|v| v.as_u64());
    if found != Some(u64::from(FORMAT_VERSION)) {
        return Err(LoadError::Version {
            path: path.to_path_buf(),
            found,
            expected: FORMAT_VERSION,
        });
    }
    // Parsed again from the text, not the value: errors keep their position.
    serde_json::from_str(text).map_err(corrupt)
}
