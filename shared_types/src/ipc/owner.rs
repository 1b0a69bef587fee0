//! iceoryx2 resources for their owner only.
//!
//! iceoryx2 0.10 creates its shared memory and files owner-only, with two
//! exceptions that no config setting changes: the domain's global
//! management segment (`/dev/shm/<prefix>*.global_mgmt`) is made
//! read-write for everyone (so that several users can share a domain), and
//! its directories under the root path are readable (and some searchable)
//! by group and others. Its permissions are set with `fchmod` after
//! creation, so a umask does not help either.
//!
//! [`restrict_to_owner`] closes that: every file and directory of the
//! domain owned by this process's user loses its group and other bits,
//! and one owned by another user is refused by name (someone else created
//! it first and could write into it). Every Droneport process calls it
//! after creating its node and opening its services; the processes of a
//! deployment run as one dedicated user (README, "Local processes").

use std::fs;
use std::io;
use std::os::unix::fs::{MetadataExt, PermissionsExt};
use std::path::{Path, PathBuf};

use iceoryx2::config::Config;

/// Where POSIX shared memory lives on Linux.
pub const SHM_DIR: &str = "/dev/shm";

/// Why the domain's resources could not be made owner-only.
#[derive(Debug, thiserror::Error)]
pub enum OwnerError {
    /// A file or directory of the domain belongs to another user.
    #[error(
        "{path}: belongs to uid {owner}, this process runs as uid {ours}: another user created \
         this iceoryx2 resource first and can write into it; remove it (or use an own \
         --iox-root/--iox-prefix) and run every Droneport process as one dedicated user"
    )]
    Foreign {
        path: PathBuf,
        owner: u32,
        ours: u32,
    },
    /// A file's mode could not be read or changed.
    #[error("{path}: cannot make it owner-only: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: io::Error,
    },
}

/// What [`restrict_to_owner`] did.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Restricted {
    /// Files and directories looked at.
    pub checked: usize,
    /// Those whose group or other bits were removed.
    pub changed: Vec<PathBuf>,
}

/// Removes group and other permissions from every file and directory of
/// the iceoryx2 domain `cfg` (its root path, and its shared memory in
/// [`SHM_DIR`] by prefix) and refuses any that another user owns.
/// Idempotent: a process that finds everything owner-only changes nothing.
///
/// ```
/// use std::os::unix::fs::MetadataExt;
/// use iceoryx2::prelude::*;
/// use shared_types::ipc::{domain_config, restrict_to_owner, shm_files};
///
/// let dir = tempfile::tempdir()?;
/// let prefix = format!("doc_owner_{}_", std::process::id());
/// let cfg = domain_config(Some(&dir.path().display().to_string()), Some(&prefix))?;
/// let node = NodeBuilder::new().config(&cfg).create::<ipc::Service>()?;
/// restrict_to_owner(&cfg)?;
/// for f in shm_files(&cfg)? {
///     assert_eq!(std::fs::metadata(&f)?.mode() & 0o077, 0, "{}", f.display());
/// }
/// # drop(node);
/// # unsafe { iceoryx2::testing::remove_global_mgmt_segment::<ipc::Service>(&cfg) }.ok();
/// # Ok::<_, Box<dyn std::error::Error>>(())
/// ```
pub fn restrict_to_owner(cfg: &Config) -> Result<Restricted, OwnerError> {
    let ours = own_uid()?;
    let mut done = Restricted::default();
    let root = PathBuf::from(cfg.global.root_path().to_string());
    let mut paths = Vec::new();
    collect(&root, &mut paths)?;
    paths.extend(shm_files(cfg).map_err(|source| OwnerError::Io {
        path: SHM_DIR.into(),
        source,
    })?);
    for path in paths {
        let meta = match fs::symlink_metadata(&path) {
            Ok(m) => m,
            // Removed meanwhile (a node or port of another process ended).
            Err(e) if e.kind() == io::ErrorKind::NotFound => continue,
            Err(source) => return Err(OwnerError::Io { path, source }),
        };
        if meta.file_type().is_symlink() {
            continue;
        }
        done.checked += 1;
        if meta.uid() != ours {
            return Err(OwnerError::Foreign {
                path,
                owner: meta.uid(),
                ours,
            });
        }
        let mode = meta.mode() & 0o7777;
        if mode & 0o077 != 0 {
            let perms = fs::Permissions::from_mode(mode & 0o700);
            match fs::set_permissions(&path, perms) {
                Ok(()) => done.changed.push(path),
                Err(e) if e.kind() == io::ErrorKind::NotFound => {}
                Err(source) => return Err(OwnerError::Io { path, source }),
            }
        }
    }
    if !done.changed.is_empty() {
        tracing::info!(
            changed = done.changed.len(),
            checked = done.checked,
            "iceoryx2 resources made owner-only"
        );
    }
    Ok(done)
}

/// The domain's shared memory objects: the entries of [`SHM_DIR`] whose
/// name starts with the domain's file prefix.
pub fn shm_files(cfg: &Config) -> io::Result<Vec<PathBuf>> {
    let prefix = cfg.global.prefix.to_string();
    let mut out = Vec::new();
    let entries = match fs::read_dir(SHM_DIR) {
        Ok(e) => e,
        Err(e) if e.kind() == io::ErrorKind::NotFound => return Ok(out),
        Err(e) => return Err(e),
    };
    for entry in entries {
        let entry = entry?;
        if entry.file_name().to_string_lossy().starts_with(&prefix) {
            out.push(entry.path());
        }
    }
    Ok(out)
}

/// `dir` and everything below it, directories before their contents.
fn collect(dir: &Path, out: &mut Vec<PathBuf>) -> Result<(), OwnerError> {
    let entries = match fs::read_dir(dir) {
        Ok(e) => e,
        Err(e) if e.kind() == io::ErrorKind::NotFound => return Ok(()),
        Err(source) => {
            return Err(OwnerError::Io {
                path: dir.into(),
                source,
            });
        }
    };
    out.push(dir.into());
    for entry in entries {
        let entry = entry.map_err(|source| OwnerError::Io {
            path: dir.into(),
            source,
        })?;
        let path = entry.path();
        match entry.file_type() {
            Ok(t) if t.is_dir() => collect(&path, out)?,
            _ => out.push(path),
        }
    }
    Ok(())
}

/// The effective uid of this process: the owner of `/proc/self`.
fn own_uid() -> Result<u32, OwnerError> {
    fs::metadata("/proc/self")
        .map(|m| m.uid())
        .map_err(|source| OwnerError::Io {
            path: "/proc/self".into(),
            source,
        })
}
