//! `[vehicle.signing]` / `[station.signing]` and the key files they name:
//! who may command a UAV over a link is who holds its MAVLink 2 key.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

/// `signing` of one link: MAVLink 2 signing with a shared secret key.
/// With it, frames not signed with the key (or replayed) are dropped and
/// counted, every frame sent is signed, and MAVLink 1 (which cannot be
/// signed) is refused unless `allow_mavlink1`. Without it (the default)
/// the link believes whoever speaks: acceptable on loopback for SITL, not
/// over a radio.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LinkSigningConfig {
    /// File holding the 32-byte key as 64 hex digits (`openssl rand -hex
    /// 32`), readable by its owner only; relative to the deployment file's
    /// directory.
    pub key_file: PathBuf,
    /// MAVLink link id written into our signatures (the receiver keeps one
    /// timestamp stream per link id, system and component).
    pub link_id: u8,
    /// Accept MAVLink 1 frames, unsigned by nature: only for a peer that
    /// cannot speak MAVLink 2, and it weakens the link to unsigned.
    #[serde(default)]
    pub allow_mavlink1: bool,
}

impl LinkSigningConfig {
    /// `key_file` resolved for the deployment file at `deployment_file`
    /// (relative: next to it, whatever the working directory).
    pub fn key_file_in(&self, deployment_file: &Path) -> PathBuf {
        if self.key_file.is_absolute() {
            return self.key_file.clone();
        }
        let base = deployment_file.parent().unwrap_or_else(|| Path::new(""));
        base.join(&self.key_file)
    }
}

/// Why a key file cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum KeyError {
    /// The file could not be read.
    #[error("cannot read {path:?}: {source}")]
    Read {
        path: PathBuf,
        source: std::io::Error,
    },
    /// Group or others may read it: the key is no secret any more.
    #[error(
        "expected a key file only its owner may read (chmod 600), got mode {mode:04o} on {path:?}"
    )]
    Exposed { path: PathBuf, mode: u32 },
    /// Not 64 hex digits.
    #[error("expected 64 hex digits (a 32-byte key) in {path:?}, got {what}")]
    Format { path: PathBuf, what: String },
}

/// Longest key file read: 64 digits and white space fit many times.
const MAX_KEY_FILE_LEN: u64 = 1024;

/// Reads a key file: 64 hex digits, surrounding white space allowed, mode
/// 0600 or stricter (the key is the whole of the link's authority).
pub fn read_key_file(path: &Path) -> Result<[u8; 32], KeyError> {
    let read = |source| KeyError::Read {
        path: path.to_path_buf(),
        source,
    };
    let meta = std::fs::metadata(path).map_err(read)?;
    // Never read a device, FIFO or large file named by mistake.
    if !meta.is_file() || meta.len() > MAX_KEY_FILE_LEN {
        return Err(KeyError::Format {
            path: path.to_path_buf(),
            what: "no regular file of at most 1 KiB".into(),
        });
    }
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        let mode = meta.permissions().mode() & 0o7777;
        if mode & 0o077 != 0 {
            return Err(KeyError::Exposed {
                path: path.to_path_buf(),
                mode,
            });
        }
    }
    let text = std::fs::read_to_string(path).map_err(read)?;
    parse_key(text.trim()).map_err(|what| KeyError::Format {
        path: path.to_path_buf(),
        what,
    })
}

/// 64 hex digits to 32 bytes; what was found instead, in words.
pub fn parse_key(hex: &str) -> Result<[u8; 32], String> {
    let digits: Vec<u8> = hex.bytes().collect();
    if digits.len() != 64 {
        return Err(format!("{} characters", digits.len()));
    }
    let mut key = [0u8; 32];
    for (i, pair) in digits.chunks(2).enumerate() {
        let nibble = |c: u8| (c as char).to_digit(16);
        match (nibble(pair[0]), nibble(pair[1])) {
            (Some(h), Some(l)) => key[i] = (h * 16 + l) as u8,
            _ => return Err(format!("a character that is no hex digit at {}", 2 * i)),
        }
    }
    if key == [0; 32] {
        // MAVLink's SETUP_SIGNING uses the all-zero key for "signing off".
        return Err("the all-zero key, which means signing off".into());
    }
    Ok(key)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_parse_and_bad_ones_say_why() {
        let hex = "00112233445566778899aabbccddeeff00112233445566778899AABBCCDDEEFF";
        let k = parse_key(hex).unwrap();
        assert_eq!((k[0], k[1], k[15], k[31]), (0x00, 0x11, 0xff, 0xff));
        assert_eq!(parse_key("abc").unwrap_err(), "3 characters");
        let bad = hex.replacen('a', "g", 1);
        assert!(parse_key(&bad).unwrap_err().contains("no hex digit"));
        assert!(parse_key(&"0".repeat(64)).unwrap_err().contains("all-zero"));
    }

    #[test]
    fn key_files_must_be_private() {
        use std::os::unix::fs::PermissionsExt;
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("k.key");
        std::fs::write(&path, format!("{}\n", "ab".repeat(32))).unwrap();
        std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o644)).unwrap();
        let e = read_key_file(&path).unwrap_err().to_string();
        assert!(
            e.contains("chmod 600") && e.contains("0644") && e.contains("k.key"),
            "{e}"
        );
        std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o600)).unwrap();
        assert_eq!(read_key_file(&path).unwrap(), [0xab; 32]);
        let e = read_key_file(&dir.path().join("none.key"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("cannot read") && e.contains("none.key"), "{e}");
        let e = read_key_file(dir.path()).unwrap_err().to_string();
        assert!(e.contains("no regular file"), "{e}");
    }
}
