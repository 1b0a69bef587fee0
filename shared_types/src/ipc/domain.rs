//! Which iceoryx2 "world" a process joins: by default the machine's, or an
//! isolated one (its own root path and file prefix) so that tests and
//! side-by-side deployments never see each other's services.

use iceoryx2::config::Config;
use iceoryx2::prelude::*;

/// Why a domain could not be set up.
#[derive(Debug, thiserror::Error)]
pub enum DomainError {
    /// The root path is not a valid iceoryx2 path (absolute, ends with '/').
    #[error("iceoryx2 root path {0:?}: expected an absolute directory path")]
    Root(String),
    /// The prefix is not a valid iceoryx2 file name.
    #[error("iceoryx2 prefix {0:?}: expected a short file-name prefix ([A-Za-z0-9_.-])")]
    Prefix(String),
}

/// The default config, with `root` (a directory) and `prefix` replaced
/// where given.
pub fn domain_config(root: Option<&str>, prefix: Option<&str>) -> Result<Config, DomainError> {
    let mut cfg = Config::default();
    if let Some(root) = root {
        let dir = if root.ends_with('/') {
            root.to_string()
        } else {
            format!("{root}/")
        };
        let path = Path::new(dir.as_bytes()).map_err(|_| DomainError::Root(root.to_string()))?;
        cfg.global.set_root_path(&path);
    }
    if let Some(prefix) = prefix {
        cfg.global.prefix = FileName::new(prefix.as_bytes())
            .map_err(|_| DomainError::Prefix(prefix.to_string()))?;
    }
    Ok(cfg)
}
