//! The pre-shared link key: generation (`navcam keygen`), the key file (64 hex digits, readable
//! by its owner only), and the per-direction HMAC-SHA256 keys derived from it.

use super::repr::{Direction, TAG_LEN};
use hmac::{Hmac, KeyInit, Mac};
use sha2::Sha256;
use std::fmt;
use std::path::{Path, PathBuf};

type HmacSha256 = Hmac<Sha256>;

/// Length of the master key in bytes.
pub const KEY_LEN: usize = 32;

/// Labels for the per-direction key derivation (also used by `deploy/pepper/navcam_bridge.py`).
const LABEL_AGENT_TO_ROBOT: &[u8] = b"navcam wire v1 agent->robot";
const LABEL_ROBOT_TO_AGENT: &[u8] = b"navcam wire v1 robot->agent";

/// Problems with a key file.
#[derive(Debug, thiserror::Error)]
pub enum KeyError {
    #[error("cannot read key file {path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error(
        "key file {path} is accessible by group or others (mode {mode:04o}); \
         restrict it with `chmod 600 {path}`"
    )]
    Permissions { path: PathBuf, mode: u32 },
    #[error(
        "key file {path} is not a navcam key: {detail} (expected 64 hex digits; make one with `navcam keygen > FILE`)"
    )]
    Format { path: PathBuf, detail: String },
    #[error("the operating system's random number generator failed: {0}")]
    Rng(String),
}

/// The 32-byte master key shared by the agent and the robot.
#[derive(Clone, PartialEq, Eq)]
pub struct Key([u8; KEY_LEN]);

impl fmt::Debug for Key {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("Key(<redacted>)")
    }
}

impl Key {
    pub fn from_bytes(bytes: [u8; KEY_LEN]) -> Key {
        Key(bytes)
    }

    /// A fresh key from the operating system's random number generator.
    pub fn generate() -> Result<Key, KeyError> {
        use rand::TryRng;
        let mut bytes = [0u8; KEY_LEN];
        rand::rngs::SysRng
            .try_fill_bytes(&mut bytes)
            .map_err(|e| KeyError::Rng(e.to_string()))?;
        Ok(Key(bytes))
    }

    pub fn as_bytes(&self) -> &[u8; KEY_LEN] {
        &self.0
    }

    /// The key file's text: 64 lowercase hex digits and a newline.
    pub fn to_hex_line(&self) -> String {
        format!("{}\n", hex::encode(self.0))
    }

    /// Parses the key file's text (surrounding whitespace is ignored).
    pub fn from_hex(text: &str) -> Result<Key, String> {
        let t = text.trim();
        if t.len() != 2 * KEY_LEN {
            return Err(format!(
                "{} characters instead of {}",
                t.chars().count(),
                2 * KEY_LEN
            ));
        }
        let mut bytes = [0u8; KEY_LEN];
        hex::decode_to_slice(t, &mut bytes).map_err(|e| e.to_string())?;
        Ok(Key(bytes))
    }

    /// Loads a key file, refusing files that group or others may read or write.
    pub fn load(path: &Path) -> Result<Key, KeyError> {
        let io = |source| KeyError::Io {
            path: path.to_path_buf(),
            source,
        };
        let meta = std::fs::metadata(path).map_err(io)?;
        #[cfg(unix)]
        {
            use std::os::unix::fs::PermissionsExt;
            let mode = meta.permissions().mode() & 0o7777;
            if mode & 0o077 != 0 {
                return Err(KeyError::Permissions {
                    path: path.to_path_buf(),
                    mode,
                });
            }
        }
        if !meta.is_file() {
            return Err(KeyError::Format {
                path: path.to_path_buf(),
                detail: "not a regular file".into(),
            });
        }
        if meta.len() > 1024 {
            return Err(KeyError::Format {
                path: path.to_path_buf(),
                detail: format!("{} bytes long", meta.len()),
            });
        }
        let bytes = std::fs::read(path).map_err(io)?;
        let text = std::str::from_utf8(&bytes).map_err(|_| KeyError::Format {
            path: path.to_path_buf(),
            detail: "not text".into(),
        })?;
        Key::from_hex(text).map_err(|detail| KeyError::Format {
            path: path.to_path_buf(),
            detail,
        })
    }
}

/// The two direction keys derived from a [`Key`], ready to tag and verify datagrams without
/// re-hashing the key each time.
#[derive(Clone)]
pub struct LinkKeys {
    agent_to_robot: HmacSha256,
    robot_to_agent: HmacSha256,
}

impl fmt::Debug for LinkKeys {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("LinkKeys(<redacted>)")
    }
}

impl LinkKeys {
    pub fn new(key: &Key) -> LinkKeys {
        let derive = |label: &[u8]| -> HmacSha256 {
            let sub = mac_with(&key.0).chain_update(label).finalize().into_bytes();
            mac_with(&sub)
        };
        LinkKeys {
            agent_to_robot: derive(LABEL_AGENT_TO_ROBOT),
            robot_to_agent: derive(LABEL_ROBOT_TO_AGENT),
        }
    }

    fn mac(&self, dir: Direction) -> HmacSha256 {
        match dir {
            Direction::AgentToRobot => self.agent_to_robot.clone(),
            Direction::RobotToAgent => self.robot_to_agent.clone(),
        }
    }

    /// The truncated tag of `data` for direction `dir`.
    pub fn tag(&self, dir: Direction, data: &[u8]) -> [u8; TAG_LEN] {
        let full = self.mac(dir).chain_update(data).finalize().into_bytes();
        let mut tag = [0u8; TAG_LEN];
        tag.copy_from_slice(&full[..TAG_LEN]);
        tag
    }

    /// Whether `tag` is `data`'s truncated tag for `dir`, compared in constant time.
    pub fn verify(&self, dir: Direction, data: &[u8], tag: &[u8]) -> bool {
        tag.len() == TAG_LEN
            && self
                .mac(dir)
                .chain_update(data)
                .verify_truncated_left(tag)
                .is_ok()
    }
}

fn mac_with(key: &[u8]) -> HmacSha256 {
    match HmacSha256::new_from_slice(key) {
        Ok(m) => m,
        // HMAC accepts keys of any length.
        Err(e) => unreachable!("HMAC rejected a key: {e}"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Write;

    #[test]
    fn hmac_matches_rfc4231_case_2() {
        // RFC 4231 test case 2: key "Jefe", data "what do ya want for nothing?".
        let tag = mac_with(b"Jefe")
            .chain_update(b"what do ya want for nothing?")
            .finalize()
            .into_bytes();
        assert_eq!(
            hex::encode(tag),
            "5bdcc146bf60754e6a042426089575c75a003f089d2739839dec58b964ec3843"
        );
    }

    #[test]
    fn generated_keys_differ_and_roundtrip_through_hex() {
        let a = Key::generate().unwrap();
        let b = Key::generate().unwrap();
        assert_ne!(a, b);
        let line = a.to_hex_line();
        assert_eq!(line.len(), 65);
        assert_eq!(Key::from_hex(&line).unwrap(), a);
    }

    #[test]
    fn bad_key_text_is_refused() {
        assert!(Key::from_hex("abc").is_err());
        assert!(Key::from_hex(&"zz".repeat(32)).is_err());
        assert!(Key::from_hex(&"00".repeat(33)).is_err());
    }

    #[cfg(unix)]
    #[test]
    fn key_files_must_be_private() {
        use std::os::unix::fs::PermissionsExt;
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("key");
        let key = Key::generate().unwrap();
        std::fs::File::create(&path)
            .unwrap()
            .write_all(key.to_hex_line().as_bytes())
            .unwrap();
        std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o644)).unwrap();
        let err = Key::load(&path).unwrap_err();
        assert!(matches!(err, KeyError::Permissions { mode: 0o644, .. }));
        assert!(err.to_string().contains("chmod 600"), "{err}");
        std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o600)).unwrap();
        assert_eq!(Key::load(&path).unwrap(), key);

        std::fs::write(&path, "not a key\n").unwrap();
        assert!(matches!(Key::load(&path), Err(KeyError::Format { .. })));
        assert!(matches!(
            Key::load(&dir.path().join("missing")),
            Err(KeyError::Io { .. })
        ));
    }
}
