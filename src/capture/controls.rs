//! Camera controls set at start so that both eyes see alike: the plan (which V4L2 controls,
//! by id, with which values, in which order) and the report of what a camera accepted.
//!
//! The values are those of the Microsoft LifeCam Studio (USB 045e:0772) through the kernel's
//! UVC driver, whose controls and ranges are (`v4l2-ctl -L`):
//!
//! | control | id | range (default) |
//! | --- | --- | --- |
//! | brightness | 0x00980900 | 30..255 (133) |
//! | contrast | 0x00980901 | 0..10 (5) |
//! | saturation | 0x00980902 | 0..200 (83) |
//! | white_balance_automatic | 0x0098090c | bool (1) |
//! | power_line_frequency | 0x00980918 | menu 0 off, 1 50 Hz, 2 60 Hz (2) |
//! | white_balance_temperature | 0x0098091a | 2800..10000 (4500) |
//! | sharpness | 0x0098091b | 0..50 (25) |
//! | backlight_compensation | 0x0098091c | 0..10 (0) |
//! | auto_exposure | 0x009a0901 | menu 1 manual, 3 aperture priority (3) |
//! | exposure_time_absolute | 0x009a0902 | 1..10000 in 100 us (156) |
//! | exposure_dynamic_framerate | 0x009a0903 | bool (0) |
//! | focus_absolute | 0x009a090a | 0..40 (0) |
//! | focus_automatic_continuous | 0x009a090c | bool (1) |
//!
//! Controls are set by id (names changed across kernels: `exposure_auto` became
//! `auto_exposure`, `focus_auto` became `focus_automatic_continuous`). Automatic modes are
//! switched off before their manual values are written, because the driver refuses a manual
//! value while its automatic mode is on. Whatever a camera rejects is reported, not fatal: an
//! eye with a slightly different exposure is better than no eye.

use super::CaptureConfig;

/// V4L2 control ids (linux/v4l2-controls.h).
pub mod cid {
    pub const BRIGHTNESS: u32 = 0x0098_0900;
    pub const CONTRAST: u32 = 0x0098_0901;
    pub const SATURATION: u32 = 0x0098_0902;
    pub const AUTO_WHITE_BALANCE: u32 = 0x0098_090c;
    pub const POWER_LINE_FREQUENCY: u32 = 0x0098_0918;
    pub const WHITE_BALANCE_TEMPERATURE: u32 = 0x0098_091a;
    pub const SHARPNESS: u32 = 0x0098_091b;
    pub const BACKLIGHT_COMPENSATION: u32 = 0x0098_091c;
    pub const EXPOSURE_AUTO: u32 = 0x009a_0901;
    pub const EXPOSURE_ABSOLUTE: u32 = 0x009a_0902;
    pub const EXPOSURE_AUTO_PRIORITY: u32 = 0x009a_0903;
    pub const FOCUS_ABSOLUTE: u32 = 0x009a_090a;
    pub const FOCUS_AUTO: u32 = 0x009a_090c;

    /// `V4L2_EXPOSURE_MANUAL` for [`EXPOSURE_AUTO`].
    pub const EXPOSURE_MANUAL: i64 = 1;
}

/// A control value.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ControlValue {
    Bool(bool),
    Int(i64),
}

impl std::fmt::Display for ControlValue {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            ControlValue::Bool(b) => write!(f, "{}", *b as u8),
            ControlValue::Int(v) => write!(f, "{v}"),
        }
    }
}

/// One control to set.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ControlSetting {
    pub name: &'static str,
    pub id: u32,
    pub value: ControlValue,
}

/// The controls to set, in order, for `cfg`.
pub fn plan(cfg: &CaptureConfig) -> Vec<ControlSetting> {
    use ControlValue::{Bool, Int};
    let s = |name, id, value| ControlSetting { name, id, value };
    let power_line = match cfg.power_line_hz {
        50 => 1,
        60 => 2,
        _ => 0,
    };
    vec![
        // Automatic modes off first.
        s("focus_automatic_continuous", cid::FOCUS_AUTO, Bool(false)),
        s(
            "auto_exposure",
            cid::EXPOSURE_AUTO,
            Int(cid::EXPOSURE_MANUAL),
        ),
        // A constant frame rate in the dark: never lengthen frames for exposure.
        s(
            "exposure_dynamic_framerate",
            cid::EXPOSURE_AUTO_PRIORITY,
            Bool(false),
        ),
        s(
            "white_balance_automatic",
            cid::AUTO_WHITE_BALANCE,
            Bool(false),
        ),
        // Then the manual values.
        s("focus_absolute", cid::FOCUS_ABSOLUTE, Int(cfg.focus)),
        s(
            "exposure_time_absolute",
            cid::EXPOSURE_ABSOLUTE,
            Int(cfg.exposure),
        ),
        s(
            "white_balance_temperature",
            cid::WHITE_BALANCE_TEMPERATURE,
            Int(cfg.white_balance_k),
        ),
        s(
            "power_line_frequency",
            cid::POWER_LINE_FREQUENCY,
            Int(power_line),
        ),
        s("brightness", cid::BRIGHTNESS, Int(cfg.brightness)),
        s("contrast", cid::CONTRAST, Int(cfg.contrast)),
        s("saturation", cid::SATURATION, Int(cfg.saturation)),
        s("sharpness", cid::SHARPNESS, Int(cfg.sharpness)),
        s(
            "backlight_compensation",
            cid::BACKLIGHT_COMPENSATION,
            Int(cfg.backlight_compensation),
        ),
    ]
}

/// What one camera made of the plan.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct ControlReport {
    /// Controls set and read back with the value asked for.
    pub applied: Vec<&'static str>,
    /// Controls the camera refused, read back differently, or does not have: `(name, why)`.
    pub rejected: Vec<(&'static str, String)>,
}

impl ControlReport {
    pub fn is_clean(&self) -> bool {
        self.rejected.is_empty()
    }

    /// One line: `"13 set"` or `"11 set; rejected: focus_absolute (...), ..."`.
    pub fn summary(&self) -> String {
        if self.rejected.is_empty() {
            format!("{} set", self.applied.len())
        } else {
            let r: Vec<String> = self
                .rejected
                .iter()
                .map(|(n, why)| format!("{n} ({why})"))
                .collect();
            format!("{} set; rejected: {}", self.applied.len(), r.join(", "))
        }
    }
}

/// Applies `plan` through `set` (which writes one control and returns the value read back, or
/// why it failed) and reports the outcome.
pub fn apply(
    plan: &[ControlSetting],
    mut set: impl FnMut(&ControlSetting) -> Result<ControlValue, String>,
) -> ControlReport {
    let mut report = ControlReport::default();
    for c in plan {
        match set(c) {
            Ok(v) if v == c.value => report.applied.push(c.name),
            Ok(v) => report
                .rejected
                .push((c.name, format!("asked {}, camera has {v}", c.value))),
            Err(why) => report.rejected.push((c.name, why)),
        }
    }
    report
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn automatic_modes_go_off_before_manual_values() {
        let p = plan(&CaptureConfig::default());
        let pos = |id| p.iter().position(|c| c.id == id).unwrap();
        assert!(pos(cid::FOCUS_AUTO) < pos(cid::FOCUS_ABSOLUTE));
        assert!(pos(cid::EXPOSURE_AUTO) < pos(cid::EXPOSURE_ABSOLUTE));
        assert!(pos(cid::AUTO_WHITE_BALANCE) < pos(cid::WHITE_BALANCE_TEMPERATURE));
        let pl = p[pos(cid::POWER_LINE_FREQUENCY)].value;
        assert_eq!(pl, ControlValue::Int(1), "50 Hz by default (Europe)");
        let mut ids: Vec<u32> = p.iter().map(|c| c.id).collect();
        ids.sort();
        ids.dedup();
        assert_eq!(ids.len(), p.len(), "each control once");
    }

    #[test]
    fn report_names_rejected_and_clamped_controls() {
        let p = plan(&CaptureConfig::default());
        let r = apply(&p, |c| match c.id {
            cid::FOCUS_ABSOLUTE => Err("Invalid argument (os error 22)".into()),
            cid::EXPOSURE_ABSOLUTE => Ok(ControlValue::Int(150)),
            _ => Ok(c.value),
        });
        assert_eq!(r.applied.len(), p.len() - 2);
        assert!(!r.is_clean());
        let s = r.summary();
        assert!(s.contains("focus_absolute (Invalid argument"), "{s}");
        assert!(
            s.contains("exposure_time_absolute (asked 156, camera has 150)"),
            "{s}"
        );
    }
}
