//! The navigation vocabulary shared by the simulator, the models, the decision stage and the
//! datasets: the seven headings, free distance per heading, and the direction labels.
//!
//! The **free distance** `f(theta)` of a heading is how far a corridor of width
//! [`CORRIDOR_WIDTH_M`], centred on the robot and pointing along `theta`, extends before it
//! touches an obstacle or wall, capped at [`FREE_CAP_M`]. The **label** follows from the seven
//! values by [`label_from_free`].

use serde::{Deserialize, Serialize};
use std::fmt;
use std::str::FromStr;

/// The headings navcam chooses between, in degrees (positive = counter-clockwise = left).
pub const HEADINGS_DEG: [i32; 7] = [-30, -20, -10, 0, 10, 20, 30];
/// Width of the corridor swept by the robot for free-distance purposes, in metres.
pub const CORRIDOR_WIDTH_M: f64 = 0.60;
/// Free distances are capped here, in metres.
pub const FREE_CAP_M: f64 = 2.0;
/// `f(0)` at or beyond this is Straight, in metres.
pub const STRAIGHT_MIN_M: f64 = 1.5;
/// Every heading below this is Blocked, in metres.
///
/// 1 m, not the robot's own 0.5 m: the default rig (0.95 m high, pitched 25 deg down, 48 deg
/// vertical field) sees no floor nearer than 0.83 m ahead, 0.96 m along the +-30 deg headings.
/// A label decided nearer than that is decided by what the camera cannot see: under a 0.5 m rule
/// the classifier scored 75.35 % on ground-truth masks, 798 of the 2,000 held-out labels being
/// decided in that blind zone (`models/README.md`). With 1 m every turn's best heading is in
/// view, and "Blocked" means what the camera can tell: no heading shows room for a full step
/// ([`MAX_FORWARD_MM`]). What is nearer is the safety layer's job (stereo, the obstacle memory,
/// Pepper's bumpers), as the thesis concludes.
pub const BLOCKED_MAX_M: f64 = 1.0;

/// Free distance per heading, in the order of [`HEADINGS_DEG`], in metres.
pub type FreeSpace = [f32; 7];

/// Index of heading `deg` in [`HEADINGS_DEG`].
pub fn heading_index(deg: i32) -> Option<usize> {
    HEADINGS_DEG.iter().position(|&h| h == deg)
}

/// The way to go.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub enum Label {
    Left,
    Straight,
    Right,
    Blocked,
}

impl Label {
    /// All labels, in class-index order (the models' output order).
    pub const ALL: [Label; 4] = [Label::Left, Label::Straight, Label::Right, Label::Blocked];

    /// Class index (Left 0, Straight 1, Right 2, Blocked 3).
    pub fn index(self) -> usize {
        self as usize
    }

    /// Label of class index `i`.
    pub fn from_index(i: usize) -> Option<Label> {
        Label::ALL.get(i).copied()
    }

    /// Folder and file name (`"Left"`, ...).
    pub fn name(self) -> &'static str {
        match self {
            Label::Left => "Left",
            Label::Straight => "Straight",
            Label::Right => "Right",
            Label::Blocked => "Blocked",
        }
    }

    /// The label of the mirrored image (Left and Right swap).
    pub fn mirrored(self) -> Label {
        match self {
            Label::Left => Label::Right,
            Label::Right => Label::Left,
            other => other,
        }
    }
}

impl fmt::Display for Label {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Label {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Label::ALL
            .into_iter()
            .find(|l| l.name().eq_ignore_ascii_case(s))
            .ok_or_else(|| {
                format!("unknown label {s:?} (expected Left, Straight, Right or Blocked)")
            })
    }
}

/// A set of labels: the classes a data set scores (the thesis's data has no Blocked; `navcam
/// eval --classes`). Written as names joined by commas (`Left,Straight,Right`, any case) or
/// `all`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct LabelSet(u8);

impl LabelSet {
    /// All four labels.
    pub const ALL: LabelSet = LabelSet(0b1111);
    /// Left, Straight and Right: the thesis's three classes.
    pub const DIRECTIONS: LabelSet = LabelSet(0b0111);

    /// The set of `labels`.
    pub fn of(labels: impl IntoIterator<Item = Label>) -> LabelSet {
        LabelSet(labels.into_iter().fold(0, |m, l| m | 1 << l.index()))
    }

    pub fn contains(self, l: Label) -> bool {
        self.0 & 1 << l.index() != 0
    }

    pub fn is_empty(self) -> bool {
        self.0 == 0
    }

    /// The labels of the set, in [`Label::ALL`] order.
    pub fn labels(self) -> impl Iterator<Item = Label> {
        Label::ALL.into_iter().filter(move |&l| self.contains(l))
    }

    /// The most probable label of the set under `p` (class probabilities in [`Label::ALL`]
    /// order; ties go to the earlier class). `p` giving the set no probability at all (a hard
    /// decision outside it, such as the agent's Stop) keeps its own most probable label.
    pub fn top(self, p: &[f32; 4]) -> Label {
        let best = |allowed: LabelSet| {
            allowed.labels().fold(None, |b: Option<Label>, l| match b {
                Some(b) if p[b.index()] >= p[l.index()] => Some(b),
                _ => Some(l),
            })
        };
        match best(self) {
            Some(l) if p[l.index()] > 0.0 => l,
            _ => best(LabelSet::ALL).unwrap_or(Label::Left),
        }
    }
}

impl fmt::Display for LabelSet {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if *self == LabelSet::ALL {
            return f.write_str("all");
        }
        let names: Vec<_> = self.labels().map(Label::name).collect();
        f.write_str(&names.join(","))
    }
}

impl FromStr for LabelSet {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        if s.trim().eq_ignore_ascii_case("all") {
            return Ok(LabelSet::ALL);
        }
        let set = s
            .split(',')
            .map(|part| part.trim().parse::<Label>())
            .collect::<Result<Vec<_>, _>>()
            .map(LabelSet::of)?;
        if set.is_empty() {
            return Err(format!("no labels in {s:?}"));
        }
        Ok(set)
    }
}

/// The label rule: Straight if `f(0) >= 1.5 m`; Blocked if every `f < 1.0 m`
/// ([`BLOCKED_MAX_M`]); otherwise the non-zero heading with the largest `f` (ties go to the
/// smaller `|theta|`, then to the left), which is Left for `theta > 0` and Right for `theta < 0`.
pub fn label_from_free(f: &FreeSpace) -> Label {
    if f[3] as f64 >= STRAIGHT_MIN_M {
        return Label::Straight;
    }
    if f.iter().all(|&v| (v as f64) < BLOCKED_MAX_M) {
        return Label::Blocked;
    }
    best_turn(f).1
}

/// The non-zero heading with the largest free distance under the label rule's tie-break:
/// `(heading_deg, Left|Right)`.
pub fn best_turn(f: &FreeSpace) -> (i32, Label) {
    // Candidates in tie-break order: smaller |theta| first, left before right.
    const ORDER: [usize; 6] = [4, 2, 5, 1, 6, 0];
    let mut best = ORDER[0];
    for &i in &ORDER[1..] {
        if f[i] > f[best] {
            best = i;
        }
    }
    let deg = HEADINGS_DEG[best];
    (deg, if deg > 0 { Label::Left } else { Label::Right })
}

/// Longest single step navcam commands, in millimetres.
pub const MAX_FORWARD_MM: u16 = 1000;
/// Pepper's footprint (diameter of the circle that contains its base), in metres.
pub const PEPPER_FOOTPRINT_M: f64 = 0.48;
/// Pepper's default walking speed under ALMotion.moveTo, in metres per second.
pub const PEPPER_WALK_SPEED_MPS: f64 = 0.35;
/// Pepper's default turning speed under ALMotion.moveTo, in radians per second.
pub const PEPPER_TURN_SPEED_RADPS: f64 = 1.0;

/// One motion: turn in place by `turn_deg` (a value of [`HEADINGS_DEG`], positive = left), then
/// walk `forward_mm` (0..=[`MAX_FORWARD_MM`]) straight ahead.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct MoveCmd {
    pub turn_deg: i8,
    pub forward_mm: u16,
}

impl MoveCmd {
    /// A validated move.
    pub fn new(turn_deg: i32, forward_mm: u32) -> Result<MoveCmd, String> {
        let m = MoveCmd {
            turn_deg: i8::try_from(turn_deg)
                .map_err(|_| format!("turn {turn_deg} deg is not one of {HEADINGS_DEG:?}"))?,
            forward_mm: u16::try_from(forward_mm)
                .map_err(|_| format!("forward {forward_mm} mm exceeds {MAX_FORWARD_MM} mm"))?,
        };
        m.validate()?;
        Ok(m)
    }

    /// Checks the ranges: turn in [`HEADINGS_DEG`], forward at most [`MAX_FORWARD_MM`].
    pub fn validate(&self) -> Result<(), String> {
        if heading_index(self.turn_deg as i32).is_none() {
            return Err(format!(
                "turn {} deg is not one of {HEADINGS_DEG:?}",
                self.turn_deg
            ));
        }
        if self.forward_mm > MAX_FORWARD_MM {
            return Err(format!(
                "forward {} mm exceeds {MAX_FORWARD_MM} mm",
                self.forward_mm
            ));
        }
        Ok(())
    }

    /// How long Pepper needs for this move at its default speeds.
    pub fn pepper_duration(&self) -> std::time::Duration {
        let turn = (self.turn_deg as f64).to_radians().abs() / PEPPER_TURN_SPEED_RADPS;
        let walk = self.forward_mm as f64 / 1000.0 / PEPPER_WALK_SPEED_MPS;
        std::time::Duration::from_secs_f64(turn + walk)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn label_sets_parse_print_and_pick_the_top_allowed_label() {
        let three: LabelSet = "left, STRAIGHT,Right".parse().unwrap();
        assert_eq!(three, LabelSet::DIRECTIONS);
        assert_eq!(three.to_string(), "Left,Straight,Right");
        assert_eq!("All".parse::<LabelSet>(), Ok(LabelSet::ALL));
        assert_eq!(LabelSet::ALL.to_string(), "all");
        assert!("Left,Up".parse::<LabelSet>().unwrap_err().contains("Up"));
        assert!("".parse::<LabelSet>().is_err());
        // Blocked most probable, but not among the classes scored: the next best.
        let p = [0.1, 0.3, 0.2, 0.4];
        assert_eq!(LabelSet::ALL.top(&p), Label::Blocked);
        assert_eq!(three.top(&p), Label::Straight);
        assert_eq!(
            LabelSet::of([Label::Left, Label::Right]).top(&p),
            Label::Right
        );
        // Ties go to the earlier class, as `classify::top_label`.
        assert_eq!(three.top(&[0.3, 0.3, 0.3, 0.1]), Label::Left);
        // A hard Stop (all probability on Blocked) stays Blocked.
        assert_eq!(three.top(&[0.0, 0.0, 0.0, 1.0]), Label::Blocked);
    }

    #[test]
    fn straight_when_ahead_is_clear() {
        assert_eq!(
            label_from_free(&[0.1, 0.1, 0.1, 1.5, 2.0, 2.0, 2.0]),
            Label::Straight
        );
    }

    #[test]
    fn blocked_when_everything_is_near() {
        assert_eq!(label_from_free(&[0.99; 7]), Label::Blocked);
        // A turn whose best heading has less than 1 m free is Blocked too.
        assert_eq!(
            label_from_free(&[0.3, 0.3, 0.3, 0.4, 0.9, 0.3, 0.3]),
            Label::Blocked
        );
        assert_eq!(
            label_from_free(&[0.99, 0.99, 0.99, 0.99, 1.0, 0.99, 0.99]),
            Label::Left
        );
    }

    #[test]
    fn turns_to_the_freest_heading() {
        assert_eq!(
            label_from_free(&[2.0, 0.3, 0.3, 1.0, 0.3, 0.3, 1.9]),
            Label::Right
        );
        assert_eq!(
            label_from_free(&[1.0, 0.3, 0.3, 1.0, 1.2, 0.3, 0.3]),
            Label::Left
        );
    }

    #[test]
    fn ties_prefer_small_turns_then_left() {
        // -10 and +10 tie: left wins.
        assert_eq!(
            best_turn(&[1.0, 1.0, 1.2, 0.2, 1.2, 1.0, 1.0]),
            (10, Label::Left)
        );
        // -10 beats +30 on a tie (smaller |theta|).
        assert_eq!(
            best_turn(&[0.0, 0.0, 1.2, 0.2, 0.0, 0.0, 1.2]),
            (-10, Label::Right)
        );
    }

    #[test]
    fn moves_are_validated() {
        assert!(MoveCmd::new(10, 500).is_ok());
        assert!(MoveCmd::new(15, 500).is_err());
        assert!(MoveCmd::new(0, 1001).is_err());
        assert!(MoveCmd::new(-300, 0).is_err());
        let d = MoveCmd::new(30, 350)
            .unwrap()
            .pepper_duration()
            .as_secs_f64();
        assert!((d - (30f64.to_radians() + 1.0)).abs() < 1e-9);
    }

    #[test]
    fn label_names_roundtrip() {
        for l in Label::ALL {
            assert_eq!(l.name().parse::<Label>().unwrap(), l);
            assert_eq!(Label::from_index(l.index()), Some(l));
            assert_eq!(l.mirrored().mirrored(), l);
        }
        assert!("forward".parse::<Label>().is_err());
    }
}
