//! The decision stage: fuses the direction classifier's probabilities with stereo free space,
//! applies the safety rules, smooths over recent frames and gives one [`Decision`] per frame,
//! always with its [`Reason`] (for the log and the dashboard).
//!
//! Rules, in order (the first that applies wins):
//! 1. **Nothing to go on** (no classifier output and no stereo): Stop.
//!    **Bumped**: the robot reported that the last move failed (Pepper's bumpers or its
//!    safety stop; a collision in the simulator): the next `escape_turns` decisions turn in
//!    place by 30 degrees, away from what the cameras cannot see (it stands in the blind zone
//!    at the robot's feet).
//! 2. **Obstacle in the path**: stereo, the obstacle memory or the robot's own front range
//!    reading ([`crate::range`], sent with each move's acknowledgement) has an obstacle closer
//!    than `stop_distance_m` in the straight-ahead corridor: Stop, then turn in place towards
//!    the freest heading.
//! 3. **Blocked**: the classifier's Blocked probability exceeds `blocked_prob` or is the largest
//!    of the four (current frame, not smoothed), or stereo sees every heading closer than `stop_distance_m`: Stop, then turn.
//! 4. **Low confidence**: the smoothed winning probability is below `stop_confidence`: Stop.
//! 5. Otherwise **move**: the classifier's side (Left / Straight / Right, smoothed over the last
//!    `smoothing` frames, with hysteresis against flip-flopping) picks the family of headings;
//!    stereo picks the heading inside it (the freest of 10/20/30 deg) and vetoes headings whose
//!    free distance is too short; the step is shortened to stay `clearance_m` short of the
//!    nearest obstacle on that heading, and halved when confidence is below `min_confidence`.
//!
//! Safety rules look only at the current frame, so smoothing never delays a Stop.
//! The decider keeps a fixed-size history ([`heapless::Deque`]); it does not allocate.

use crate::memory::{FloorBoundary, MemoryParams, ObstacleMemory};
use crate::nav::{FREE_CAP_M, FreeSpace, HEADINGS_DEG, Label, MoveCmd, best_turn};
use crate::range::Fan;
use crate::rig::Rig;
use serde::{Deserialize, Serialize};
use std::fmt;

/// Largest smoothing window the decider supports.
pub const MAX_SMOOTHING: usize = 16;

/// Tunables of the decision stage. Every field has a documented default.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DecideConfig {
    /// Step length of a confident move, in millimetres (default 400).
    pub step_mm: u16,
    /// An obstacle nearer than this in the path stops the robot, in metres (default 0.5).
    pub stop_distance_m: f32,
    /// Free distance kept between the end of a step and the nearest obstacle on its heading,
    /// in metres (default 0.35: Pepper's base radius plus a margin).
    pub clearance_m: f32,
    /// Below this smoothed probability a move is halved (default 0.6).
    pub min_confidence: f32,
    /// Below this smoothed probability the robot stops (default 0.4).
    pub stop_confidence: f32,
    /// A Blocked probability above this stops the robot (default 0.5).
    pub blocked_prob: f32,
    /// Number of recent frames whose probabilities are averaged, 1 = no smoothing (default 3,
    /// at most 16).
    pub smoothing: usize,
    /// Extra probability the previous side keeps as a bonus, against flip-flopping (default 0.1).
    pub hysteresis: f32,
    /// Weight of stereo free space against the classifier when choosing a heading inside the
    /// winning side and when vetoing the classifier (default 0.5; 0 = classifier only).
    pub stereo_weight: f32,
    /// After this many low-confidence stops in a row the robot turns in place to look
    /// elsewhere, instead of waiting forever (default 3; 0 = never).
    pub turn_after_stops: u32,
    /// After a move the robot reports as failed (bumped into something), this many turns in
    /// place of 30 degrees before moving on (default 2; 0 = none).
    pub escape_turns: u32,
    /// Turns of at least this many degrees are made in place, and the step waits for a look
    /// in the new direction: the floor at the robot's feet along a new heading is outside the
    /// camera's view before the turn (default 20; 0 = always turn and step together).
    pub look_after_turn_deg: u8,
    /// Remember where the floor mask and stereo showed obstacles, by dead reckoning, so that
    /// they still stop the robot once they are in the blind zone at its feet or beside it
    /// (default true; needs the rig: [`Decider::with_rig`]).
    pub memory: bool,
    /// With `memory`: obstacles that stereo saw nearer than this are remembered too, metres
    /// (0 = only the floor mask's; [`ObstacleMemory::observe_stereo`]).
    pub memory_stereo_m: f32,
    /// Use the robot's own front range reading when it reports one with a move's
    /// acknowledgement ([`crate::range`]): it caps each heading's free distance (default true;
    /// a robot that reports none leaves the decisions as without it).
    pub front_range: bool,
    /// With `front_range`: also drop the hidden feet the reading sees through
    /// ([`ObstacleMemory::rule_out_hidden`]). Default false: the fan is low and passes under
    /// seats and table tops, which also cover the bottom of the view (stop 35, `navcam sim
    /// drive`, 4 x 50 worlds: 3,261 m with 9 collisions against 2,938 m with 6 without it;
    /// [`crate::range`]).
    pub front_range_clears_hidden: bool,
    /// With `front_range` and `memory`: what the reading hits goes into the obstacle memory
    /// as seen points ([`ObstacleMemory::observe_range`]), so that a box the laser found at
    /// the robot's feet still stops a step after a turn has taken it out of the fan. Default
    /// true (stop 36, `navcam sim drive --intruders 0.05`, boxes put down in the blind zone,
    /// 3 x 20 worlds: 2 collisions against 38 without it; the static worlds, 4 x 50: 6
    /// collisions in 2,926 m against 6 in 2,938 m).
    pub front_range_memory: bool,
}

impl Default for DecideConfig {
    fn default() -> Self {
        DecideConfig {
            step_mm: 400,
            stop_distance_m: 0.5,
            clearance_m: 0.35,
            min_confidence: 0.6,
            stop_confidence: 0.4,
            blocked_prob: 0.5,
            smoothing: 3,
            hysteresis: 0.1,
            stereo_weight: 0.5,
            turn_after_stops: 3,
            escape_turns: 3,
            look_after_turn_deg: 20,
            memory: true,
            memory_stereo_m: 1.2,
            front_range: true,
            front_range_clears_hidden: false,
            front_range_memory: true,
        }
    }
}

impl DecideConfig {
    /// Checks ranges, naming the bad field.
    pub fn validate(&self) -> Result<(), String> {
        let unit = |name: &str, v: f32| {
            if (0.0..=1.0).contains(&v) {
                Ok(())
            } else {
                Err(format!("decide.{name} = {v} must be within 0..=1"))
            }
        };
        if self.step_mm > crate::nav::MAX_FORWARD_MM {
            return Err(format!(
                "decide.step_mm = {} exceeds {} mm",
                self.step_mm,
                crate::nav::MAX_FORWARD_MM
            ));
        }
        if !(self.stop_distance_m >= 0.0 && self.stop_distance_m <= FREE_CAP_M as f32) {
            return Err(format!(
                "decide.stop_distance_m = {} must be within 0..=2",
                self.stop_distance_m
            ));
        }
        if !(self.memory_stereo_m >= 0.0 && self.memory_stereo_m <= FREE_CAP_M as f32) {
            return Err(format!(
                "decide.memory_stereo_m = {} must be within 0..=2",
                self.memory_stereo_m
            ));
        }
        if !(self.clearance_m >= 0.0 && self.clearance_m <= FREE_CAP_M as f32) {
            return Err(format!(
                "decide.clearance_m = {} must be within 0..=2",
                self.clearance_m
            ));
        }
        unit("min_confidence", self.min_confidence)?;
        unit("stop_confidence", self.stop_confidence)?;
        unit("blocked_prob", self.blocked_prob)?;
        unit("hysteresis", self.hysteresis)?;
        unit("stereo_weight", self.stereo_weight)?;
        if self.smoothing == 0 || self.smoothing > MAX_SMOOTHING {
            return Err(format!(
                "decide.smoothing = {} must be within 1..={MAX_SMOOTHING}",
                self.smoothing
            ));
        }
        Ok(())
    }
}

/// What stereo says about the space ahead.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StereoView {
    /// Free distance per heading up to an obstacle stereo **saw**, metres (see
    /// [`crate::nav`]). Used beside the classifier: stereo vetoes what it sees, and floor too
    /// plain to match is left to the classifier.
    pub free: FreeSpace,
    /// Nearest seen obstacle in the straight-ahead path, metres, if any.
    pub nearest_m: Option<f32>,
    /// Free distance per heading over which the floor itself was also seen (at most `free`):
    /// what stereo alone can vouch for, used when there is no classifier.
    pub seen_free: FreeSpace,
}

/// One frame's perception, as the decider sees it.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Perception {
    /// Classifier probabilities in [`Label::ALL`] order, if the classifier ran.
    pub probs: Option<[f32; 4]>,
    /// Stereo summary, if stereo produced a usable map.
    pub stereo: Option<StereoView>,
    /// Where the floor ends in the classifier's floor mask, for the obstacle memory
    /// ([`crate::memory`]); `None` when there was no mask, or while the robot moves (the pose of
    /// a frame taken mid-move is not known).
    pub boundary: Option<FloorBoundary>,
}

/// What to tell the robot.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Action {
    /// Walk: turn by `turn_deg`, then step `forward_mm`.
    Move(MoveCmd),
    /// Stop now; then, if given, turn in place by this many degrees.
    Stop { then_turn_deg: Option<i8> },
}

/// A failure outside perception that forces a Stop (raised by the agent, not the decider).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Fault {
    /// The cameras stopped delivering pairs (unplugged, timed out).
    CameraLost,
    /// The cameras deliver the same picture again and again.
    CameraFrozen,
    /// A corrupt pair arrived.
    CorruptFrame,
    /// A model failed to run.
    ModelError,
    /// The robot did not acknowledge a command.
    LinkLost,
    /// The operator asked for a stop (dashboard, signal).
    Operator,
}

impl Fault {
    pub fn name(self) -> &'static str {
        match self {
            Fault::CameraLost => "camera lost",
            Fault::CameraFrozen => "camera frozen",
            Fault::CorruptFrame => "corrupt frame",
            Fault::ModelError => "model error",
            Fault::LinkLost => "link lost",
            Fault::Operator => "operator stop",
        }
    }
}

/// Why the decider chose its action.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Reason {
    /// A fault outside perception (camera, model, link, operator).
    Fault(Fault),
    /// Neither the classifier nor stereo gave anything.
    NoPerception,
    /// The robot reported the last move as failed (bumped): turning away.
    Bumped,
    /// The step would run into a place where an earlier move failed (metres ahead).
    Remembered { distance_m: f32 },
    /// Turning in place on in the direction of the last turns: turning back towards `label`
    /// would undo them without a step in between.
    KeepTurning { label: Label },
    /// Stereo saw an obstacle this close in the path (metres).
    ObstacleAhead { distance_m: f32 },
    /// The classifier said Blocked with this probability.
    ClassifiedBlocked { prob: f32 },
    /// Stereo saw every heading blocked.
    StereoBlocked,
    /// The classifier was unsure (smoothed winning probability).
    LowConfidence { prob: f32 },
    /// A move along the classifier's side, chosen with stereo.
    Clear {
        label: Label,
        prob: f32,
        /// Free distance of the chosen heading, if stereo was available.
        free_m: Option<f32>,
        /// The step was shortened (by free distance or low confidence).
        shortened: bool,
    },
    /// The classifier's side was vetoed by stereo, which chose this heading instead.
    StereoOverride { label: Label, free_m: f32 },
}

impl fmt::Display for Reason {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            Reason::Fault(fault) => write!(f, "fault: {}", fault.name()),
            Reason::NoPerception => write!(f, "no perception (classifier and stereo both failed)"),
            Reason::Bumped => write!(f, "the last move failed (bumped): turning away"),
            Reason::KeepTurning { label } => {
                write!(
                    f,
                    "keep turning the same way ({label} would undo the last turns)"
                )
            }
            Reason::Remembered { distance_m } => {
                write!(
                    f,
                    "bumped into something {distance_m:.2} m ahead before: turning away"
                )
            }
            Reason::ObstacleAhead { distance_m } => {
                write!(f, "obstacle {distance_m:.2} m ahead")
            }
            Reason::ClassifiedBlocked { prob } => write!(f, "classifier: blocked (p={prob:.2})"),
            Reason::StereoBlocked => write!(f, "stereo / obstacle memory: every heading blocked"),
            Reason::LowConfidence { prob } => write!(f, "low confidence (p={prob:.2})"),
            Reason::Clear {
                label,
                prob,
                free_m,
                shortened,
            } => {
                write!(f, "classifier: {label} (p={prob:.2})")?;
                if let Some(m) = free_m {
                    write!(f, ", stereo free {m:.2} m")?;
                }
                if shortened {
                    write!(f, ", short step")?;
                }
                Ok(())
            }
            Reason::StereoOverride { label, free_m } => {
                write!(f, "stereo override: {label}, free {free_m:.2} m")
            }
        }
    }
}

/// The decider's output for one frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Decision {
    pub action: Action,
    pub reason: Reason,
}

impl Decision {
    /// Heading of the action in degrees (the turn of a Stop's follow-up, 0 for a plain Stop).
    pub fn heading_deg(&self) -> i32 {
        match self.action {
            Action::Move(m) => m.turn_deg as i32,
            Action::Stop { then_turn_deg } => then_turn_deg.unwrap_or(0) as i32,
        }
    }
    /// Whether the robot is told to stop.
    pub fn is_stop(&self) -> bool {
        matches!(self.action, Action::Stop { .. })
    }

    /// A Stop forced by `fault`.
    pub fn fault(fault: Fault) -> Decision {
        Decision {
            action: Action::Stop {
                then_turn_deg: None,
            },
            reason: Reason::Fault(fault),
        }
    }

    /// The decision as a direction label, for scoring the agent against labelled data: a move
    /// (or a stop followed by a turn) by the sign of its heading, Blocked for a stop without a
    /// way out or one the classifier or stereo called blocked.
    pub fn label(&self) -> Label {
        if matches!(
            self.reason,
            Reason::ClassifiedBlocked { .. } | Reason::StereoBlocked
        ) {
            return Label::Blocked;
        }
        match self.action {
            Action::Move(m) if m.turn_deg > 0 => Label::Left,
            Action::Move(m) if m.turn_deg < 0 => Label::Right,
            Action::Move(_) => Label::Straight,
            Action::Stop {
                then_turn_deg: Some(t),
            } if t > 0 => Label::Left,
            Action::Stop {
                then_turn_deg: Some(t),
            } if t < 0 => Label::Right,
            Action::Stop { .. } => Label::Blocked,
        }
    }
}

/// The stateful decision stage.
#[derive(Clone, Debug)]
pub struct Decider {
    cfg: DecideConfig,
    history: heapless::Deque<[f32; 4], MAX_SMOOTHING>,
    last_side: Option<Label>,
    unsure_stops: u32,
    /// Escape turns still to make after a failed move, and their direction once chosen.
    escape: u32,
    escape_dir: Option<i8>,
    /// Dead-reckoned pose from the moves the robot reported (x, y metres, yaw radians), and
    /// where recent moves failed: obstacles the cameras could not see (at the robot's feet).
    odo: (f32, f32, f32),
    bumps: heapless::Deque<(f32, f32), MAX_BUMPS>,
    /// The direction of the turns in place since the last step: further turns in place keep
    /// it, so the robot does not rock left and right on the spot.
    turning: Option<i8>,
    /// Obstacles seen in the floor mask and by stereo, in the odometry frame (`cfg.memory` with
    /// a rig).
    memory: Option<ObstacleMemory>,
    /// The robot's front range reading at the current pose (free distance per heading, metres
    /// from its centre), until the next move ([`Decider::note_front_range`]).
    front: Option<FreeSpace>,
}

/// Failed-move positions remembered.
const MAX_BUMPS: usize = 8;
/// Distance from the robot's centre to its front, plus a margin (m).
const BUMP_REACH_M: f32 = 0.30;
/// A remembered obstacle this close to a step's path vetoes the step (m).
const BUMP_CLEARANCE_M: f32 = 0.35;

impl Decider {
    /// A decider; `cfg` must be valid ([`DecideConfig::validate`]).
    pub fn new(cfg: DecideConfig) -> Result<Decider, String> {
        cfg.validate()?;
        Ok(Decider {
            cfg,
            history: heapless::Deque::new(),
            last_side: None,
            unsure_stops: 0,
            escape: 0,
            escape_dir: None,
            odo: (0.0, 0.0, 0.0),
            bumps: heapless::Deque::new(),
            turning: None,
            memory: None,
            front: None,
        })
    }

    /// Gives the decider the camera geometry, which the obstacle memory needs to tell which
    /// remembered points a frame shows (no memory when `cfg.memory` is off).
    pub fn with_rig(mut self, rig: &Rig) -> Decider {
        self.memory = self.cfg.memory.then(|| {
            let params = MemoryParams {
                stereo_range_m: self.cfg.memory_stereo_m,
                ..MemoryParams::default()
            };
            ObstacleMemory::new(rig, params)
        });
        self
    }

    /// The obstacle memory, if the decider has one.
    pub fn memory(&self) -> Option<&ObstacleMemory> {
        self.memory.as_ref()
    }

    pub fn config(&self) -> &DecideConfig {
        &self.cfg
    }

    /// Forgets the history (after a stop, a reconnect or a relocation).
    pub fn reset(&mut self) {
        self.history.clear();
        self.last_side = None;
    }

    /// Forgets everything: history, turn direction, escape turns and the bump memory (a new
    /// place, or independent samples in an evaluation).
    pub fn restart(&mut self) {
        self.reset();
        self.unsure_stops = 0;
        self.escape = 0;
        self.escape_dir = None;
        self.odo = (0.0, 0.0, 0.0);
        self.bumps.clear();
        self.turning = None;
        self.front = None;
        if let Some(m) = &mut self.memory {
            m.clear();
        }
    }

    /// The robot finished `cmd`, walking `travelled_m` (dead reckoning for the bump memory).
    pub fn note_move_done(&mut self, cmd: MoveCmd, travelled_m: f32) {
        self.front = None;
        let (x, y, yaw) = &mut self.odo;
        *yaw += (cmd.turn_deg as f32).to_radians();
        *x += yaw.cos() * travelled_m;
        *y += yaw.sin() * travelled_m;
    }

    /// The robot reported `cmd` as failed after walking `travelled_m` (it bumped into
    /// something the cameras did not show): remember where, and turn away before moving on.
    pub fn note_move_failed(&mut self, cmd: MoveCmd, travelled_m: f32) {
        self.note_move_done(cmd, travelled_m);
        let (x, y, yaw) = self.odo;
        if self.bumps.is_full() {
            self.bumps.pop_front();
        }
        let _ = self
            .bumps
            .push_back((x + yaw.cos() * BUMP_REACH_M, y + yaw.sin() * BUMP_REACH_M));
        self.reset();
        self.escape = self.cfg.escape_turns;
        self.escape_dir = None;
    }

    /// The robot's front range reading ([`crate::range`]) at the pose its last move ended in:
    /// each heading's free distance from its centre to the nearest hit, metres (`None`: no
    /// reading). It holds until the next [`Decider::note_move_done`] /
    /// [`Decider::note_move_failed`]. Ignored when `cfg.front_range` is off; a reading with a
    /// value that is not finite or negative counts as none.
    pub fn note_front_range(&mut self, reading: Option<FreeSpace>) {
        self.front = reading
            .filter(|r| r.iter().all(|f| f.is_finite() && *f >= 0.0))
            .filter(|_| self.cfg.front_range);
    }

    /// The nearest remembered bump within reach of a step of `m` (distance ahead, and on
    /// which side: positive = left of the new heading).
    fn bump_in_path(&self, m: &MoveCmd) -> Option<(f32, f32)> {
        let (x, y, yaw) = self.odo;
        let h = yaw + (m.turn_deg as f32).to_radians();
        let (c, s) = (h.cos(), h.sin());
        let reach = m.forward_mm as f32 / 1000.0 + BUMP_REACH_M;
        self.bumps
            .iter()
            .filter_map(|&(bx, by)| {
                let (dx, dy) = (bx - x, by - y);
                let along = dx * c + dy * s;
                let lateral = -dx * s + dy * c;
                (along > 0.0 && along <= reach && lateral.abs() <= BUMP_CLEARANCE_M)
                    .then_some((along, lateral))
            })
            .min_by(|a, b| a.0.total_cmp(&b.0))
    }

    /// Decides for one frame.
    pub fn decide(&mut self, p: &Perception) -> Decision {
        let fan = Fan::PEPPER;
        let merged;
        let mut known = match &mut self.memory {
            Some(mem) => {
                if let Some(b) = &p.boundary {
                    mem.observe(self.odo, b);
                    if let Some(st) = &p.stereo {
                        mem.observe_stereo(self.odo, &st.free);
                    }
                }
                if let (Some(r), true) = (&self.front, self.cfg.front_range_clears_hidden) {
                    mem.rule_out_hidden(self.odo, &fan, r);
                }
                if let (Some(r), true) = (&self.front, self.cfg.front_range_memory) {
                    mem.observe_range(self.odo, &fan.hit_points(r));
                }
                Some(mem.free_space(self.odo))
            }
            None => None,
        };
        // Each heading's free distance is at most the range reading's (its nearest hit); the
        // fan's reach (within a centimetre: millimetres on the wire) means nothing was hit.
        if let Some(r) = &self.front {
            for (h, &f) in r.iter().enumerate() {
                if f < fan.max_reading_m() - 0.01 {
                    let k = known.get_or_insert([FREE_CAP_M as f32; 7]);
                    if f < k[h] {
                        log::debug!(
                            "front range: heading {} deg free {:.2} m (obstacle memory: {:.2} m)",
                            HEADINGS_DEG[h],
                            f,
                            k[h]
                        );
                    }
                    k[h] = k[h].min(f);
                }
            }
        }
        let p = match known {
            Some(k) => {
                merged = with_memory(p, k);
                &merged
            }
            None => p,
        };
        let mut d = self.decide_inner(p);
        let look = self.cfg.look_after_turn_deg;
        if let Action::Move(m) = &mut d.action {
            if look > 0 && m.turn_deg.unsigned_abs() >= look {
                m.forward_mm = 0;
            }
            if m.forward_mm > 0 {
                if let Some((along, lateral)) = self.bump_in_path(m) {
                    // Something the robot bumped into before lies on this step's path: turn
                    // away from it instead.
                    let away = if lateral > 0.0 { -30 } else { 30 };
                    self.reset();
                    d = stop(Some(away), Reason::Remembered { distance_m: along });
                }
            }
        }
        // Turns in place keep the direction of the previous ones until the robot steps.
        let in_place = match &mut d.action {
            Action::Move(m) if m.forward_mm == 0 && m.turn_deg != 0 => Some(&mut m.turn_deg),
            Action::Stop {
                then_turn_deg: Some(t),
            } if *t != 0 => Some(t),
            Action::Move(_) => {
                self.turning = None;
                None
            }
            Action::Stop { .. } => None,
        };
        let mut flipped = false;
        if let Some(t) = in_place {
            match self.turning {
                Some(dir) if dir.signum() != t.signum() => {
                    *t = -*t;
                    flipped = true;
                }
                Some(_) => {}
                None => self.turning = Some(t.signum()),
            }
        }
        if flipped {
            if let Reason::Clear { label, .. } | Reason::StereoOverride { label, .. } = d.reason {
                d.reason = Reason::KeepTurning { label };
            }
        }
        d
    }

    fn decide_inner(&mut self, p: &Perception) -> Decision {
        let cfg = &self.cfg;
        let stop_d = cfg.stop_distance_m;
        let probs = p.probs.filter(|q| q.iter().all(|v| v.is_finite()));
        if probs.is_none() && p.stereo.is_none() {
            self.reset();
            return stop(None, Reason::NoPerception);
        }
        if self.escape > 0 {
            self.escape -= 1;
            let dir = *self.escape_dir.get_or_insert_with(|| {
                if freest_turn(p.stereo.as_ref().map(|s| &s.free), probs.as_ref()) < 0 {
                    -30
                } else {
                    30
                }
            });
            return stop(Some(dir), Reason::Bumped);
        }

        // Safety, from the current frame only.
        if let Some(s) = &p.stereo {
            if let Some(d) = s.nearest_m.filter(|&d| d < stop_d) {
                let turn = freest_turn(Some(&s.free), probs.as_ref());
                self.reset();
                // The same stop; when the classifier also calls it blocked, that is the reason.
                let reason = match &probs {
                    Some(q) if blocked_top(q) => Reason::ClassifiedBlocked {
                        prob: q[Label::Blocked.index()],
                    },
                    _ => Reason::ObstacleAhead { distance_m: d },
                };
                return stop(Some(turn), reason);
            }
        }
        if let Some(q) = &probs {
            let pb = q[Label::Blocked.index()];
            let others = q[..3].iter().copied().fold(0.0f32, f32::max);
            if pb > cfg.blocked_prob || pb >= others {
                let turn = freest_turn(p.stereo.as_ref().map(|s| &s.free), probs.as_ref());
                self.reset();
                return stop(Some(turn), Reason::ClassifiedBlocked { prob: pb });
            }
        }
        if let Some(s) = &p.stereo {
            // Alone, stereo must also have seen the floor; beside the classifier, only seen
            // obstacles block.
            let free = if probs.is_some() {
                &s.free
            } else {
                &s.seen_free
            };
            if free.iter().all(|&f| f < stop_d) {
                let turn = freest_turn(Some(free), probs.as_ref());
                self.reset();
                return stop(Some(turn), Reason::StereoBlocked);
            }
        }

        // Smoothed classifier side.
        let Some(q) = probs else {
            // Stereo only: go the freest way.
            let s = p.stereo.expect("checked above");
            return self.stereo_only(&s.seen_free);
        };
        if self.history.len() >= cfg.smoothing {
            self.history.pop_front();
        }
        let _ = self.history.push_back(q);
        let n = self.history.len() as f32;
        let mut avg = [0f32; 4];
        for h in &self.history {
            for (a, v) in avg.iter_mut().zip(h) {
                *a += v / n;
            }
        }
        let mut side_score = [
            avg[Label::Left.index()],
            avg[Label::Straight.index()],
            avg[Label::Right.index()],
        ];
        if let Some(last) = self.last_side {
            side_score[side_slot(last)] += cfg.hysteresis;
        }
        let sides = [Label::Left, Label::Straight, Label::Right];
        let mut best = 1;
        for i in [0, 2] {
            if side_score[i] > side_score[best] {
                best = i;
            }
        }
        let label = sides[best];
        let prob = avg[label.index()];
        if prob < cfg.stop_confidence {
            self.last_side = None;
            self.unsure_stops += 1;
            let turn = (cfg.turn_after_stops > 0 && self.unsure_stops >= cfg.turn_after_stops)
                .then(|| {
                    self.unsure_stops = 0;
                    self.history.clear();
                    freest_turn(p.stereo.as_ref().map(|s| &s.free), Some(&q))
                });
            return stop(turn, Reason::LowConfidence { prob });
        }
        self.unsure_stops = 0;

        let mut shortened = prob < cfg.min_confidence;
        let mut step = if shortened {
            cfg.step_mm / 2
        } else {
            cfg.step_mm
        };
        let Some(s) = p.stereo else {
            self.last_side = Some(label);
            let turn = match label {
                Label::Left => 30,
                Label::Right => -30,
                _ => 0,
            };
            return Decision {
                action: Action::Move(MoveCmd {
                    turn_deg: turn,
                    forward_mm: step,
                }),
                reason: Reason::Clear {
                    label,
                    prob,
                    free_m: None,
                    shortened,
                },
            };
        };

        // Heading inside the side, by stereo; veto if its free distance is too short.
        // Left / Right mean the straight corridor is blocked within 1.5 m: the widest turn
        // comes first, so that without a clear stereo preference the robot turns well away
        // (in place, then looks again: `look_after_turn_deg`).
        let family: &[usize] = match label {
            Label::Left => &[6, 5, 4],
            Label::Right => &[0, 1, 2],
            _ => &[3],
        };
        let mut hi = family[0];
        for &i in &family[1..] {
            if s.free[i] > s.free[hi] + 0.05 {
                hi = i;
            }
        }
        let need = stop_d + cfg.clearance_m * cfg.stereo_weight * 2.0;
        if s.free[hi] < need && cfg.stereo_weight > 0.0 {
            // The classifier's side is not free enough: take the freest heading overall.
            let (deg, l) = freest_heading(&s.free);
            let i = crate::nav::heading_index(deg).expect("heading from table");
            let free = s.free[i];
            self.last_side = Some(l);
            let forward = step_within(step, free, cfg.clearance_m);
            return Decision {
                action: Action::Move(MoveCmd {
                    turn_deg: deg as i8,
                    forward_mm: forward,
                }),
                reason: Reason::StereoOverride {
                    label: l,
                    free_m: free,
                },
            };
        }
        let free = s.free[hi];
        let limited = step_within(step, free, cfg.clearance_m);
        if limited < step {
            shortened = true;
            step = limited;
        }
        self.last_side = Some(label);
        Decision {
            action: Action::Move(MoveCmd {
                turn_deg: HEADINGS_DEG[hi] as i8,
                forward_mm: step,
            }),
            reason: Reason::Clear {
                label,
                prob,
                free_m: Some(free),
                shortened,
            },
        }
    }

    fn stereo_only(&mut self, free: &FreeSpace) -> Decision {
        let (deg, l) = freest_heading(free);
        let i = crate::nav::heading_index(deg).expect("heading from table");
        let fwd = step_within(self.cfg.step_mm / 2, free[i], self.cfg.clearance_m);
        self.last_side = Some(l);
        Decision {
            action: Action::Move(MoveCmd {
                turn_deg: deg as i8,
                forward_mm: fwd,
            }),
            reason: Reason::StereoOverride {
                label: l,
                free_m: free[i],
            },
        }
    }
}

/// `p` with the obstacle memory's free distances `mem` (each heading already capped by the
/// robot's front range reading) merged into the stereo view: each heading keeps the shorter,
/// and the nearest obstacle in the path is the nearer of the two. Without stereo the memory
/// stands alone (it vouches for no floor: `seen_free` is 0).
fn with_memory(p: &Perception, mem: FreeSpace) -> Perception {
    let cap = FREE_CAP_M as f32;
    let mem_nearest = (mem[3] < cap).then_some(mem[3]);
    let nearer = |a: Option<f32>, b: Option<f32>| match (a, b) {
        (Some(a), Some(b)) => Some(a.min(b)),
        (a, b) => a.or(b),
    };
    let stereo = match p.stereo {
        Some(s) => {
            let mut v = s;
            for (f, m) in v.free.iter_mut().zip(mem) {
                *f = f.min(m);
            }
            for (f, m) in v.seen_free.iter_mut().zip(mem) {
                *f = f.min(m);
            }
            v.nearest_m = nearer(s.nearest_m, mem_nearest);
            Some(v)
        }
        None if p.probs.is_some() && mem.iter().any(|&f| f < cap) => Some(StereoView {
            free: mem,
            nearest_m: mem_nearest,
            seen_free: [0.0; 7],
        }),
        None => None,
    };
    Perception { stereo, ..*p }
}

fn stop(then_turn_deg: Option<i8>, reason: Reason) -> Decision {
    Decision {
        action: Action::Stop { then_turn_deg },
        reason,
    }
}

fn side_slot(l: Label) -> usize {
    match l {
        Label::Left => 0,
        Label::Right => 2,
        _ => 1,
    }
}

/// Whether Blocked is the classifier's most likely class.
fn blocked_top(q: &[f32; 4]) -> bool {
    q[Label::Blocked.index()] >= q[..3].iter().copied().fold(0.0f32, f32::max)
}

/// Longest step not exceeding `step` that stays `clearance` short of `free` (0 when none).
fn step_within(step: u16, free: f32, clearance: f32) -> u16 {
    let room_mm = ((free - clearance) * 1000.0).max(0.0);
    (step as f32).min(room_mm) as u16
}

/// The heading with the most free space (ties: straight, then smaller turns, then left).
fn freest_heading(free: &FreeSpace) -> (i32, Label) {
    let (deg, l) = best_turn(free);
    let i = crate::nav::heading_index(deg).expect("heading from table");
    if free[3] >= free[i] {
        (0, Label::Straight)
    } else {
        (deg, l)
    }
}

/// A chosen heading with less stereo free space than this (m) is turned away from as far as
/// possible after a stop (about the robot's footprint, and the default `stop_distance_m`; fixed,
/// as the label rule's 0.5 m was before stop 17, so that configuration does not change it. The
/// label rule's Blocked is now the wider [`crate::nav::BLOCKED_MAX_M`], what the camera sees).
const SHORT_M: f32 = 0.5;

/// A side's free distance must beat the classifier's side by this much (m) to be taken
/// instead of it after a stop.
const SIDE_MARGIN_M: f32 = 0.5;

/// The turn after a stop: towards the freest non-zero heading by stereo (and the obstacle
/// memory), else 30 deg towards the classifier's likelier side, else 30 deg left. When the
/// classifier prefers a side, its freest heading is taken unless the other side is clearly
/// freer (by [`SIDE_MARGIN_M`]): the classifier has learnt which way scenes like this one open
/// up, including floor outside the view, which free distances cannot say.
fn freest_turn(free: Option<&FreeSpace>, probs: Option<&[f32; 4]>) -> i8 {
    match (free, probs) {
        (Some(f), _) if f.iter().any(|&v| v > 0.0) => {
            let (mut deg, _) = best_turn(f);
            if let Some(p) = probs {
                let (pl, pr) = (p[Label::Left.index()], p[Label::Right.index()]);
                // Headings of the classifier's side, widest last (ties go to the smaller turn).
                let side: &[usize] = if pl > pr { &[4, 5, 6] } else { &[2, 1, 0] };
                let mut best = side[0];
                for &k in &side[1..] {
                    if f[k] > f[best] {
                        best = k;
                    }
                }
                let i = crate::nav::heading_index(deg).expect("heading from table");
                if f[best] + SIDE_MARGIN_M >= f[i] {
                    deg = HEADINGS_DEG[best];
                }
            }
            // When even the best is short, turn as far as possible to look for a way out.
            let i = crate::nav::heading_index(deg).expect("heading from table");
            if f[i] < SHORT_M {
                if deg > 0 { 30 } else { -30 }
            } else {
                deg as i8
            }
        }
        (_, Some(p)) if p[Label::Right.index()] > p[Label::Left.index()] => -30,
        _ => 30,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn probs(l: f32, s: f32, r: f32, b: f32) -> Option<[f32; 4]> {
        Some([l, s, r, b])
    }
    fn stereo(free: FreeSpace) -> Option<StereoView> {
        Some(StereoView {
            free,
            nearest_m: Some(free[3]).filter(|&d| d < FREE_CAP_M as f32),
            seen_free: free,
        })
    }
    fn decider() -> Decider {
        Decider::new(DecideConfig::default()).unwrap()
    }

    #[test]
    fn a_remembered_obstacle_in_the_blind_zone_stops_the_step() {
        use crate::memory::{BoundaryFinder, test_mask};
        let rig = Rig::default();
        let finder = BoundaryFinder::new(&rig, MemoryParams::default());
        // A low box 1.0..1.2 m ahead, 0.5 m wide: the first frame sees its foot at 1.0 m.
        let boxed = |x: f64, y: f64| (1.0..1.2).contains(&x) && y.abs() < 0.25;
        let far = finder.find(&test_mask(&rig, boxed));
        // After a 0.4 m step it is 0.6..0.8 m ahead: below the view (the camera sees floor only
        // from 0.83 m on), and the classifier and stereo see nothing.
        let near = finder.find(&test_mask(&rig, |x, y| boxed(x + 0.4, y)));
        let see = |b| Perception {
            probs: probs(0.0, 0.9, 0.05, 0.05),
            stereo: stereo([2.0; 7]),
            boundary: b,
        };
        for with_memory in [true, false] {
            let mut dec = decider();
            if with_memory {
                dec = dec.with_rig(&rig);
            }
            let d = dec.decide(&see(far));
            let Action::Move(m) = d.action else {
                panic!("{d:?}")
            };
            assert_eq!((m.turn_deg, m.forward_mm), (0, 400), "{d:?}");
            dec.note_move_done(m, 0.4);
            let d = dec.decide(&see(near));
            // How far the robot would walk towards the box (its foot is 0.6 m ahead).
            let towards = match d.action {
                Action::Move(m) if m.turn_deg == 0 => m.forward_mm,
                _ => 0,
            };
            if with_memory {
                assert!(towards <= 260, "keeps the clearance: {d:?}");
            } else {
                assert_eq!(towards, 400, "blind without memory: {d:?}");
            }
        }
        // A restart forgets it.
        let mut dec = decider().with_rig(&rig);
        dec.decide(&see(far));
        assert!(!dec.memory().unwrap().points().is_empty());
        dec.restart();
        assert!(dec.memory().unwrap().points().is_empty());
    }

    #[test]
    fn the_robots_front_range_stops_for_what_the_cameras_miss_until_the_next_move() {
        let rig = Rig::default();
        // The cameras see a free way straight ahead; the robot's front laser has something
        // 0.42 m ahead (a low box in the blind zone).
        let clear = Perception {
            probs: probs(0.02, 0.95, 0.02, 0.01),
            stereo: stereo([2.0; 7]),
            boundary: None,
        };
        let only_probs = Perception {
            stereo: None,
            ..clear
        };
        for (name, p) in [("stereo", clear), ("classifier only", only_probs)] {
            let mut dec = decider().with_rig(&rig);
            dec.note_front_range(Some(Fan::PEPPER.reading([(0.42, 0.1)])));
            let d = dec.decide(&p);
            // At 0.42 m: the reading's own distance, or the obstacle memory's point made of it
            // (`Fan::hit_points`), which lies within a few centimetres of the hit.
            assert!(
                matches!(d.reason, Reason::ObstacleAhead { distance_m } if (distance_m - 0.42).abs() < 0.03)
                    && d.is_stop(),
                "{name}: {d:?}"
            );
            // The reading belongs to the pose it was taken at: after a turn it is gone. The box
            // is still 0.41 m ahead, 0.12 m right of the path, and the obstacle memory's point
            // of it keeps the robot from stepping in; without that memory nothing does.
            dec.note_move_done(MoveCmd::new(30, 0).unwrap(), 0.0);
            let d = dec.decide(&p);
            assert!(
                !matches!(d.action, Action::Move(m) if m.turn_deg == 0 && m.forward_mm > 0),
                "{name}: {d:?}"
            );
            let mut forgetful = Decider::new(DecideConfig {
                front_range_memory: false,
                ..DecideConfig::default()
            })
            .unwrap()
            .with_rig(&rig);
            forgetful.note_front_range(Some(Fan::PEPPER.reading([(0.42, 0.1)])));
            assert!(forgetful.decide(&p).is_stop(), "{name}");
            forgetful.note_move_done(MoveCmd::new(30, 0).unwrap(), 0.0);
            let d = forgetful.decide(&p);
            assert!(!d.is_stop(), "{name}: {d:?}");
        }
        // 0.7 m ahead on the right of the path, inside the stop distance plus the clearance:
        // the robot takes a heading clear of it rather than the straight step.
        let mut dec = decider().with_rig(&rig);
        dec.note_front_range(Some(Fan::PEPPER.reading([(0.7, -0.25)])));
        let d = dec.decide(&clear);
        let Action::Move(m) = d.action else {
            panic!("{d:?}")
        };
        assert!(m.turn_deg > 0, "{d:?}");
        // The fan's maximum means nothing hit, also as the bridge sends it (1556 mm): no
        // change, and no stereo view made of it where there is none.
        for reading in [
            Fan::PEPPER.reading([]),
            [1556u16; 7].map(|mm| mm as f32 / 1000.0),
        ] {
            for p in [clear, only_probs] {
                dec.restart();
                dec.note_front_range(Some(reading));
                let d = dec.decide(&p);
                let mut plain = decider().with_rig(&rig);
                assert_eq!(d, plain.decide(&p), "{reading:?}");
            }
        }
        // Switched off, or not a number: ignored.
        let mut off = Decider::new(DecideConfig {
            front_range: false,
            ..DecideConfig::default()
        })
        .unwrap()
        .with_rig(&rig);
        off.note_front_range(Some(Fan::PEPPER.reading([(0.42, 0.1)])));
        assert!(!off.decide(&clear).is_stop());
        dec.restart();
        dec.note_front_range(Some([f32::NAN; 7]));
        assert!(!dec.decide(&clear).is_stop());
    }

    #[test]
    fn a_front_range_reading_rules_out_the_hidden_feet_it_sees_through() {
        use crate::memory::{BoundaryFinder, test_mask};
        let rig = Rig::default();
        let finder = BoundaryFinder::new(&rig, MemoryParams::default());
        // Something low covers the bottom rows of the middle columns: the mask cannot tell how
        // near it stands, so its foot is assumed 0.45 m nearer than the nearest visible floor.
        let covered = finder.find(&test_mask(&rig, |x, y| x < 0.95 && y.abs() < 0.15));
        let p = Perception {
            probs: probs(0.02, 0.95, 0.02, 0.01),
            stereo: stereo([2.0; 7]),
            boundary: covered,
        };
        let clears = || {
            Decider::new(DecideConfig {
                front_range_clears_hidden: true,
                ..DecideConfig::default()
            })
            .unwrap()
            .with_rig(&rig)
        };
        let mut dec = clears();
        let d = dec.decide(&p);
        assert!(
            matches!(d.reason, Reason::ObstacleAhead { .. }),
            "a hidden foot stops it: {d:?}"
        );
        // By default a reading that hits nothing leaves it (the fan could pass under a seat).
        let mut dec = decider().with_rig(&rig);
        dec.note_front_range(Some(Fan::PEPPER.reading([(1.2, 0.0)])));
        assert!(dec.decide(&p).is_stop());
        // The front laser hits nothing in the corridor within 1.2 m: the hidden feet in its
        // fan cannot be there (the mask is wrong: a rug or a dark patch read as not floor).
        let mut dec = clears();
        dec.note_front_range(Some(Fan::PEPPER.reading([(1.2, 0.0)])));
        let d = dec.decide(&p);
        let Action::Move(m) = d.action else {
            panic!("{d:?}")
        };
        assert_eq!(m.turn_deg, 0, "{d:?}");
        assert!(
            dec.memory()
                .unwrap()
                .points()
                .iter()
                .all(|q| !q.hidden || q.x > 1.0),
            "{:?}",
            dec.memory().unwrap().points()
        );
        // A hit 0.45 m ahead confirms an obstacle: the robot stops.
        let mut dec = clears();
        dec.note_front_range(Some(Fan::PEPPER.reading([(0.45, 0.0)])));
        assert!(dec.decide(&p).is_stop());
    }

    #[test]
    fn an_obstacle_stereo_saw_is_remembered_after_the_turn_away_from_it() {
        let rig = Rig::default();
        // The floor mask shows floor everywhere (a table top over visible floor): only stereo
        // sees the obstacle, 0.45 m ahead across the middle corridors.
        let open = open_floor(&rig);
        let first = Perception {
            probs: probs(0.05, 0.9, 0.03, 0.02),
            stereo: stereo([2.0, 2.0, 0.45, 0.45, 0.45, 2.0, 2.0]),
            boundary: open,
        };
        // After the turn (20 or 30 deg) it is at the edge of the view or beyond it, and stereo
        // sees nothing.
        let after = Perception {
            stereo: stereo([2.0; 7]),
            ..first
        };
        for with_memory in [true, false] {
            let mut dec = decider();
            if with_memory {
                dec = dec.with_rig(&rig);
            }
            let d = dec.decide(&first);
            let Action::Stop {
                then_turn_deg: Some(t),
            } = d.action
            else {
                panic!("stops for the obstacle: {d:?}")
            };
            assert!(t.abs() >= 20, "{d:?}");
            dec.note_move_done(MoveCmd::new(t as i32, 0).unwrap(), 0.0);
            let d = dec.decide(&after);
            let ahead = straight_step_mm(&d);
            if with_memory {
                // The obstacle's near edge is now 0.39-0.42 m ahead, 0.15-0.23 m to the side:
                // inside the path of Pepper's 0.48 m footprint.
                assert!(ahead < 100, "walks into its side: {d:?}");
            } else {
                assert_eq!(ahead, 400, "forgets it without memory: {d:?}");
            }
        }
    }

    /// How far a decision walks straight ahead (0 for a turn or a stop).
    fn straight_step_mm(d: &Decision) -> u16 {
        match d.action {
            Action::Move(m) if m.turn_deg == 0 => m.forward_mm,
            _ => 0,
        }
    }

    /// The floor boundary of a view that shows floor everywhere.
    fn open_floor(rig: &Rig) -> Option<crate::memory::FloorBoundary> {
        use crate::memory::{BoundaryFinder, test_mask};
        BoundaryFinder::new(rig, MemoryParams::default()).find(&test_mask(rig, |_, _| false))
    }

    #[test]
    fn what_the_laser_hit_is_remembered_after_the_turn_away_from_it() {
        let rig = Rig::default();
        // Neither camera sees anything: a box in the blind zone, 0.35 m ahead, that only the
        // front laser hits.
        let open = open_floor(&rig);
        let p = Perception {
            probs: probs(0.05, 0.9, 0.03, 0.02),
            stereo: stereo([2.0; 7]),
            boundary: open,
        };
        for remember in [true, false] {
            let mut dec = Decider::new(DecideConfig {
                front_range_memory: remember,
                ..DecideConfig::default()
            })
            .unwrap()
            .with_rig(&rig);
            dec.note_front_range(Some(Fan::PEPPER.reading([(0.35, 0.0)])));
            let d = dec.decide(&p);
            let Action::Stop {
                then_turn_deg: Some(t),
            } = d.action
            else {
                panic!("stops for the box: {d:?}")
            };
            dec.note_move_done(MoveCmd::new(t as i32, 0).unwrap(), 0.0);
            // After the turn the box is beside the robot, out of the fan: nothing hit.
            dec.note_front_range(Some(Fan::PEPPER.reading([])));
            let d = dec.decide(&p);
            let ahead = straight_step_mm(&d);
            if remember {
                assert!(ahead < 100, "walks into its side: {d:?}");
            } else {
                assert_eq!(ahead, 400, "forgets it without the memory: {d:?}");
            }
        }
    }

    #[test]
    fn after_a_stop_the_turn_follows_the_classifier_unless_the_other_side_is_clearly_freer() {
        let left = [0.7, 0.1, 0.1, 0.1];
        // The right is a little freer: the classifier's left wins.
        let f = [1.2, 1.0, 0.9, 0.3, 0.9, 1.0, 1.0];
        assert_eq!(freest_turn(Some(&f), Some(&left)), 20);
        // Much freer: the right wins.
        let f = [2.0, 1.0, 0.9, 0.3, 0.9, 1.0, 1.0];
        assert_eq!(freest_turn(Some(&f), Some(&left)), -30);
        // Without the classifier, the freest heading.
        assert_eq!(freest_turn(Some(&f), None), -30);
        // An obstacle ahead that the classifier also calls blocked stops with that reason.
        let d = decider().decide(&Perception {
            probs: probs(0.1, 0.05, 0.15, 0.7),
            stereo: stereo([1.0, 1.0, 0.6, 0.3, 0.6, 1.0, 1.0]),
            boundary: None,
        });
        assert!(
            matches!(d.reason, Reason::ClassifiedBlocked { .. }),
            "{d:?}"
        );
        assert_eq!(d.label(), Label::Blocked);
    }

    #[test]
    fn defaults_are_valid_and_checked() {
        assert!(DecideConfig::default().validate().is_ok());
        let bad = DecideConfig {
            smoothing: 0,
            ..Default::default()
        };
        assert!(bad.validate().unwrap_err().contains("smoothing"));
        let bad = DecideConfig {
            blocked_prob: 1.5,
            ..Default::default()
        };
        assert!(bad.validate().unwrap_err().contains("blocked_prob"));
        assert!(Decider::new(bad).is_err());
    }

    #[test]
    fn nothing_known_means_stop() {
        let d = decider().decide(&Perception::default());
        assert_eq!(
            d.action,
            Action::Stop {
                then_turn_deg: None
            }
        );
        assert_eq!(d.reason, Reason::NoPerception);
        // NaN probabilities count as no classifier.
        let d = decider().decide(&Perception {
            probs: probs(f32::NAN, 0.5, 0.5, 0.0),
            stereo: None,
            boundary: None,
        });
        assert!(d.is_stop());
    }

    #[test]
    fn near_obstacle_stops_even_when_classifier_says_straight() {
        let mut dec = decider();
        for _ in 0..5 {
            dec.decide(&Perception {
                probs: probs(0.0, 1.0, 0.0, 0.0),
                stereo: stereo([2.0; 7]),
                boundary: None,
            });
        }
        // The obstacle appears: the very next frame stops (no smoothing lag), then turns to
        // the freest heading (-20 here).
        let free = [1.0, 1.8, 0.4, 0.3, 0.3, 0.6, 0.9];
        let d = dec.decide(&Perception {
            probs: probs(0.0, 1.0, 0.0, 0.0),
            stereo: stereo(free),
            boundary: None,
        });
        assert_eq!(
            d.action,
            Action::Stop {
                then_turn_deg: Some(-20)
            }
        );
        assert!(matches!(d.reason, Reason::ObstacleAhead { distance_m } if distance_m == 0.3));
    }

    #[test]
    fn blocked_class_stops_and_turns() {
        let d = decider().decide(&Perception {
            probs: probs(0.1, 0.1, 0.2, 0.6),
            stereo: None,
            boundary: None,
        });
        assert_eq!(
            d.action,
            Action::Stop {
                then_turn_deg: Some(-30)
            }
        );
        // Stereo: an obstacle right ahead is reported as such ...
        let d = decider().decide(&Perception {
            probs: None,
            stereo: stereo([0.2; 7]),
            boundary: None,
        });
        assert!(d.is_stop());
        assert!(matches!(d.reason, Reason::ObstacleAhead { .. }));
        // ... and every heading short without a nearest point (inconsistent input) still stops.
        let d = decider().decide(&Perception {
            probs: probs(0.0, 1.0, 0.0, 0.0),
            stereo: Some(StereoView {
                free: [0.2; 7],
                nearest_m: None,
                seen_free: [0.2; 7],
            }),
            boundary: None,
        });
        assert!(d.is_stop());
        assert_eq!(d.reason, Reason::StereoBlocked);
    }

    #[test]
    fn stereo_picks_the_heading_inside_the_side() {
        let d = decider().decide(&Perception {
            probs: probs(0.9, 0.05, 0.05, 0.0),
            stereo: stereo([2.0, 2.0, 2.0, 1.0, 0.8, 2.0, 1.2]),
            boundary: None,
        });
        // The freest left heading is 20 deg; a turn that wide is made in place first.
        assert_eq!(
            d.action,
            Action::Move(MoveCmd {
                turn_deg: 20,
                forward_mm: 0
            })
        );
        // Where 10 deg is clearly the freest, the robot turns and steps at once.
        let d = decider().decide(&Perception {
            probs: probs(0.9, 0.05, 0.05, 0.0),
            stereo: stereo([2.0, 2.0, 2.0, 1.0, 2.0, 1.5, 1.2]),
            boundary: None,
        });
        assert_eq!(
            d.action,
            Action::Move(MoveCmd {
                turn_deg: 10,
                forward_mm: 400
            })
        );
    }

    #[test]
    fn step_is_shortened_near_obstacles_and_when_unsure() {
        let d = decider().decide(&Perception {
            probs: probs(0.0, 0.95, 0.05, 0.0),
            stereo: stereo([2.0, 2.0, 2.0, 1.0, 2.0, 2.0, 2.0]),
            boundary: None,
        });
        // 1.0 m free, 0.35 m clearance: at most 650 mm; the full step is 400.
        assert_eq!(
            d.action,
            Action::Move(MoveCmd {
                turn_deg: 0,
                forward_mm: 400
            })
        );
        let d = decider().decide(&Perception {
            probs: probs(0.0, 0.95, 0.05, 0.0),
            stereo: stereo([2.0, 2.0, 2.0, 0.7, 2.0, 2.0, 2.0]),
            boundary: None,
        });
        // 0.7 m free is below stop+clearance: stereo overrides to the freest heading.
        assert!(matches!(d.reason, Reason::StereoOverride { .. }), "{:?}", d);
        let d = decider().decide(&Perception {
            probs: probs(0.3, 0.5, 0.2, 0.0),
            stereo: None,
            boundary: None,
        });
        assert_eq!(
            d.action,
            Action::Move(MoveCmd {
                turn_deg: 0,
                forward_mm: 200
            })
        );
        let d = decider().decide(&Perception {
            probs: probs(0.35, 0.3, 0.35, 0.0),
            stereo: None,
            boundary: None,
        });
        assert!(matches!(d.reason, Reason::LowConfidence { .. }));
        assert!(d.is_stop());
    }

    #[test]
    fn smoothing_and_hysteresis_resist_one_frame_flips() {
        let mut dec = decider();
        let free = Some(StereoView {
            free: [2.0; 7],
            nearest_m: None,
            seen_free: [2.0; 7],
        });
        for _ in 0..3 {
            let d = dec.decide(&Perception {
                probs: probs(0.8, 0.1, 0.1, 0.0),
                stereo: free,
                boundary: None,
            });
            assert!(d.heading_deg() > 0);
        }
        // One frame that says Right does not flip the decision.
        let d = dec.decide(&Perception {
            probs: probs(0.1, 0.1, 0.8, 0.0),
            stereo: free,
            boundary: None,
        });
        assert!(d.heading_deg() > 0, "{d:?}");
        // A sustained change does, once the robot has stepped (until then turns in place keep
        // their direction, so that the robot does not rock on the spot).
        let mut last = d;
        for _ in 0..3 {
            last = dec.decide(&Perception {
                probs: probs(0.1, 0.1, 0.8, 0.0),
                stereo: free,
                boundary: None,
            });
        }
        assert!(last.heading_deg() > 0, "{last:?}");
        assert!(matches!(
            last.reason,
            Reason::KeepTurning {
                label: Label::Right
            }
        ));
        let stepped = (0..4).any(|_| {
            let d = dec.decide(&Perception {
                probs: probs(0.05, 0.9, 0.05, 0.0),
                stereo: free,
                boundary: None,
            });
            matches!(d.action, Action::Move(m) if m.forward_mm > 0)
        });
        assert!(stepped);
        for _ in 0..3 {
            last = dec.decide(&Perception {
                probs: probs(0.1, 0.1, 0.8, 0.0),
                stereo: free,
                boundary: None,
            });
        }
        assert!(last.heading_deg() < 0, "{last:?}");
    }

    #[test]
    fn persistent_doubt_turns_to_look_elsewhere() {
        let mut dec = decider();
        let unsure = Perception {
            probs: probs(0.3, 0.32, 0.34, 0.04),
            stereo: None,
            boundary: None,
        };
        assert_eq!(
            dec.decide(&unsure).action,
            Action::Stop {
                then_turn_deg: None
            }
        );
        assert_eq!(
            dec.decide(&unsure).action,
            Action::Stop {
                then_turn_deg: None
            }
        );
        // The third stop in a row turns (towards the likelier side: right).
        assert_eq!(
            dec.decide(&unsure).action,
            Action::Stop {
                then_turn_deg: Some(-30)
            }
        );
        assert_eq!(
            dec.decide(&unsure).action,
            Action::Stop {
                then_turn_deg: None
            }
        );
    }

    #[test]
    fn decisions_map_to_labels() {
        let mv = |t, f| Decision {
            action: Action::Move(MoveCmd {
                turn_deg: t,
                forward_mm: f,
            }),
            reason: Reason::NoPerception,
        };
        assert_eq!(mv(20, 400).label(), Label::Left);
        assert_eq!(mv(-10, 400).label(), Label::Right);
        assert_eq!(mv(0, 400).label(), Label::Straight);
        let st = |t, reason| Decision {
            action: Action::Stop { then_turn_deg: t },
            reason,
        };
        assert_eq!(
            st(Some(30), Reason::ObstacleAhead { distance_m: 0.3 }).label(),
            Label::Left
        );
        assert_eq!(
            st(Some(30), Reason::ClassifiedBlocked { prob: 0.9 }).label(),
            Label::Blocked
        );
        assert_eq!(Decision::fault(Fault::CameraLost).label(), Label::Blocked);
        assert_eq!(
            Decision::fault(Fault::ModelError).reason.to_string(),
            "fault: model error"
        );
    }

    #[test]
    fn reasons_read_well() {
        let r = Reason::Clear {
            label: Label::Left,
            prob: 0.91,
            free_m: Some(1.5),
            shortened: true,
        };
        assert_eq!(
            r.to_string(),
            "classifier: Left (p=0.91), stereo free 1.50 m, short step"
        );
        assert_eq!(
            Reason::ObstacleAhead { distance_m: 0.42 }.to_string(),
            "obstacle 0.42 m ahead"
        );
    }

    #[test]
    fn a_failed_move_turns_away_then_never_steps_into_the_same_place() {
        let mut dec = decider();
        let clear = Perception {
            probs: probs(0.05, 0.9, 0.03, 0.02),
            stereo: stereo([2.0; 7]),
            boundary: None,
        };
        // Confident and clear: a straight step.
        let d = dec.decide(&clear);
        let Action::Move(m) = d.action else {
            panic!("{d:?}")
        };
        assert_eq!((m.turn_deg, m.forward_mm), (0, 400));
        // The robot bumps into something the cameras did not show, 0.1 m into the step.
        dec.note_move_failed(m, 0.1);
        let escapes: Vec<Decision> = (0..3).map(|_| dec.decide(&clear)).collect();
        for e in &escapes {
            assert_eq!(e.reason, Reason::Bumped);
            assert!(matches!(e.action, Action::Stop { then_turn_deg: Some(t) } if t.abs() == 30));
        }
        // The escape turns all go the same way; the robot turns them (90 deg) ...
        let Action::Stop {
            then_turn_deg: Some(t),
        } = escapes[0].action
        else {
            unreachable!()
        };
        for _ in 0..3 {
            dec.note_move_done(
                MoveCmd {
                    turn_deg: t,
                    forward_mm: 0,
                },
                0.0,
            );
        }
        // ... and may step on now: the bump is beside its path.
        assert!(matches!(dec.decide(&clear).action, Action::Move(m) if m.forward_mm > 0));
        // Turned back towards it, a straight step is vetoed by the memory, however clear the
        // pictures look.
        for _ in 0..3 {
            dec.note_move_done(
                MoveCmd {
                    turn_deg: -t,
                    forward_mm: 0,
                },
                0.0,
            );
        }
        let d = dec.decide(&clear);
        assert!(
            matches!(d.reason, Reason::Remembered { distance_m } if distance_m < 0.5),
            "{d:?}"
        );
        assert!(d.is_stop());
    }

    #[test]
    fn wide_turns_are_made_in_place() {
        let mut dec = decider();
        // The classifier says Left; stereo cannot tell the left headings apart.
        let d = dec.decide(&Perception {
            probs: probs(0.9, 0.05, 0.03, 0.02),
            stereo: stereo([2.0; 7]),
            boundary: None,
        });
        let Action::Move(m) = d.action else {
            panic!("{d:?}")
        };
        assert_eq!((m.turn_deg, m.forward_mm), (30, 0));
        // With look_after_turn_deg = 0 the step comes with the turn.
        let mut dec = Decider::new(DecideConfig {
            look_after_turn_deg: 0,
            ..DecideConfig::default()
        })
        .unwrap();
        let d = dec.decide(&Perception {
            probs: probs(0.9, 0.05, 0.03, 0.02),
            stereo: stereo([2.0; 7]),
            boundary: None,
        });
        assert!(matches!(d.action, Action::Move(m) if m.turn_deg == 30 && m.forward_mm == 400));
    }

    #[test]
    fn blocked_as_the_top_class_stops_even_below_the_threshold() {
        let d = decider().decide(&Perception {
            probs: probs(0.3, 0.0, 0.25, 0.45),
            stereo: stereo([2.0; 7]),
            boundary: None,
        });
        assert!(
            matches!(d.reason, Reason::ClassifiedBlocked { .. }),
            "{d:?}"
        );
    }
}
