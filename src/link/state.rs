//! The robot's persistent replay floor: a one-line text file holding the highest sequence
//! number the robot accepted, restored after a restart so that datagrams recorded before it
//! cannot be replayed (see the parent module). The Pepper bridge reads and writes the same
//! format.

use std::io;
use std::path::{Path, PathBuf};

/// Problems with the state file.
#[derive(Debug, thiserror::Error)]
pub enum StateError {
    #[error("cannot read state file {path}: {source}")]
    Read {
        path: PathBuf,
        #[source]
        source: io::Error,
    },
    #[error(
        "state file {path} does not hold a sequence number ({text:?}); delete it to reset the replay floor"
    )]
    Format { path: PathBuf, text: String },
    #[error("cannot write state file {path}: {source}")]
    Write {
        path: PathBuf,
        #[source]
        source: io::Error,
    },
}

/// Reads the persisted floor; `None` if the file does not exist yet.
pub fn load_floor(path: &Path) -> Result<Option<u64>, StateError> {
    let text = match std::fs::read_to_string(path) {
        Ok(t) => t,
        Err(e) if e.kind() == io::ErrorKind::NotFound => return Ok(None),
        Err(source) => {
            return Err(StateError::Read {
                path: path.to_path_buf(),
                source,
            });
        }
    };
    text.trim()
        .parse::<u64>()
        .map(Some)
        .map_err(|_| StateError::Format {
            path: path.to_path_buf(),
            text: text.chars().take(40).collect(),
        })
}

/// Writes the floor atomically (a temporary file renamed over the old one).
pub fn store_floor(path: &Path, floor: u64) -> Result<(), StateError> {
    let err = |source| StateError::Write {
        path: path.to_path_buf(),
        source,
    };
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(".tmp");
    let tmp = PathBuf::from(tmp);
    std::fs::write(&tmp, format!("{floor}\n")).map_err(err)?;
    std::fs::rename(&tmp, path).map_err(err)
}

/// The floor a robot starts with: the persisted one, raised to `clock_floor` (the robot's
/// wall clock minus the allowed skew) when that check is enabled.
pub fn initial_floor(persisted: Option<u64>, clock_floor: Option<u64>) -> u64 {
    persisted.unwrap_or(0).max(clock_floor.unwrap_or(0))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn floor_roundtrips_and_bad_files_are_named() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("floor");
        assert_eq!(load_floor(&p).unwrap(), None);
        store_floor(&p, 1_700_000_000_123_456).unwrap();
        assert_eq!(load_floor(&p).unwrap(), Some(1_700_000_000_123_456));
        std::fs::write(&p, "garbage").unwrap();
        let e = load_floor(&p).unwrap_err();
        assert!(e.to_string().contains("floor"), "{e}");
        assert_eq!(initial_floor(Some(5), Some(9)), 9);
        assert_eq!(initial_floor(Some(5), None), 5);
        assert_eq!(initial_floor(None, None), 0);
    }
}
