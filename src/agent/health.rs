//! Health checks around the pipeline: a frozen-camera detector and systemd notification
//! (`READY=1` at start, `WATCHDOG=1` from the frame loop), so a hung agent is restarted by
//! systemd while the robot's own link watchdog has already stopped Pepper.

use crate::source::StereoFrame;
use std::os::unix::net::UnixDatagram;

/// Flags a camera that keeps delivering the same picture (a wedged driver or a USB hub that
/// replays its last buffer): `frames` consecutive pairs whose sampled pixels are all equal to
/// the previous pair's.
#[derive(Clone, Debug)]
pub struct FreezeDetector {
    limit: u32,
    last: Option<u64>,
    repeats: u32,
}

impl FreezeDetector {
    /// `limit` = 0 disables the check.
    pub fn new(limit: u32) -> Self {
        FreezeDetector {
            limit,
            last: None,
            repeats: 0,
        }
    }

    /// A fingerprint of both images: FNV-1a over every 7th pixel. Sensor noise makes real
    /// consecutive frames differ; an exact repeat of both eyes means the pictures are stale.
    fn fingerprint(frame: &StereoFrame) -> u64 {
        let mut h: u64 = 0xcbf2_9ce4_8422_2325;
        for img in [&frame.left, &frame.right] {
            for p in img.data().iter().step_by(7) {
                for &b in p {
                    h ^= b as u64;
                    h = h.wrapping_mul(0x0000_0100_0000_01b3);
                }
            }
        }
        h
    }

    /// Feeds one pair; returns true while the camera counts as frozen.
    pub fn check(&mut self, frame: &StereoFrame) -> bool {
        if self.limit == 0 {
            return false;
        }
        let h = Self::fingerprint(frame);
        if self.last == Some(h) {
            self.repeats = self.repeats.saturating_add(1);
        } else {
            self.repeats = 0;
        }
        self.last = Some(h);
        self.repeats >= self.limit
    }
}

/// systemd's notification socket (`$NOTIFY_SOCKET`), opened once; every call is a no-op when
/// the agent is not run by systemd with `Type=notify`.
pub struct SystemdNotify {
    socket: Option<(UnixDatagram, std::path::PathBuf)>,
}

impl SystemdNotify {
    pub fn from_env() -> Self {
        let socket = std::env::var_os("NOTIFY_SOCKET").and_then(|p| {
            let path = std::path::PathBuf::from(p);
            // Abstract sockets (leading '@') are not supported by std; skip them.
            if path.to_string_lossy().starts_with('@') {
                log::warn!("abstract NOTIFY_SOCKET is not supported; not notifying systemd");
                return None;
            }
            UnixDatagram::unbound().ok().map(|s| (s, path))
        });
        SystemdNotify { socket }
    }

    fn send(&self, msg: &[u8]) {
        if let Some((s, path)) = &self.socket {
            if let Err(e) = s.send_to(msg, path) {
                log::debug!("sd_notify failed: {e}");
            }
        }
    }

    /// Tells systemd the agent is up.
    pub fn ready(&self) {
        self.send(b"READY=1");
    }

    /// Pings the systemd watchdog (call at least twice per `WatchdogSec`).
    pub fn watchdog(&self) {
        self.send(b"WATCHDOG=1");
    }

    /// Tells systemd the agent is shutting down.
    pub fn stopping(&self) {
        self.send(b"STOPPING=1");
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::image::Rgb;

    #[test]
    fn repeated_pictures_count_as_frozen() {
        let mut f = StereoFrame::with_size(16, 8);
        let mut det = FreezeDetector::new(3);
        let mut noisy = 0u8;
        // Changing pictures never freeze.
        for _ in 0..10 {
            noisy = noisy.wrapping_add(1);
            f.left.data_mut()[0] = [noisy, 0, 0];
            assert!(!det.check(&f));
        }
        // The same picture: frozen after 3 repeats.
        assert!(!det.check(&f));
        assert!(!det.check(&f));
        assert!(det.check(&f));
        // A new picture clears it.
        f.right = Rgb::filled(16, 8, [9, 9, 9]);
        assert!(!det.check(&f));
        assert!(!FreezeDetector::new(0).check(&f));
    }

    #[test]
    fn notify_reaches_the_socket() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("notify");
        let server = UnixDatagram::bind(&path).unwrap();
        let n = SystemdNotify {
            socket: Some((UnixDatagram::unbound().unwrap(), path)),
        };
        n.ready();
        n.watchdog();
        let mut buf = [0u8; 64];
        let k = server.recv(&mut buf).unwrap();
        assert_eq!(&buf[..k], b"READY=1");
        let k = server.recv(&mut buf).unwrap();
        assert_eq!(&buf[..k], b"WATCHDOG=1");
        // Without NOTIFY_SOCKET nothing happens (and nothing fails).
        SystemdNotify { socket: None }.watchdog();
    }
}
