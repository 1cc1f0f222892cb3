//! The agent's decision as a closed-loop driving policy ([`AgentPolicy`], for
//! `navcam sim drive --policy agent`) and as an evaluation pipeline ([`AgentPipeline`], what
//! `navcam eval` runs by default): the same perceiver and decider the robot runs, without the
//! link.

use super::perceive::Perceiver;
use crate::classify::Probabilities;
use crate::decide::{Action, Decider, Decision};
use crate::eval::{EvalError, Pipeline, Sample};
use crate::image::Rgb;
use crate::imageio::read_rgb;
use crate::nav::{Label, MoveCmd};
use crate::sim::drive::{MoveOutcome, Observation, Policy};
use crate::source::StereoFrame;

/// The move the robot makes for `d` when it cannot wait for another look: a Stop with a turn
/// turns in place; a plain Stop stays put.
pub fn decision_move(d: &Decision) -> MoveCmd {
    match d.action {
        Action::Move(m) => m,
        Action::Stop { then_turn_deg } => MoveCmd {
            turn_deg: then_turn_deg.unwrap_or(0),
            forward_mm: 0,
        },
    }
}

/// Drives with the agent's perception and decision.
pub struct AgentPolicy {
    perceiver: Perceiver,
    decider: Decider,
    last: Option<Decision>,
}

impl AgentPolicy {
    pub fn new(perceiver: Perceiver, decider: Decider) -> Self {
        AgentPolicy {
            perceiver,
            decider,
            last: None,
        }
    }
    /// The decision behind the last move.
    pub fn last_decision(&self) -> Option<Decision> {
        self.last
    }
}

impl Policy for AgentPolicy {
    fn name(&self) -> &str {
        "agent"
    }
    fn decide(&mut self, obs: &Observation<'_>) -> Result<MoveCmd, String> {
        let p = self
            .perceiver
            .perceive(obs.frame)
            .map_err(|e| e.to_string())?;
        let d = self.decider.decide(&p);
        self.last = Some(d);
        log::debug!("agent: {:?} ({}), probs {:?}", d.action, d.reason, p.probs);
        Ok(decision_move(&d))
    }
    fn outcome(&mut self, out: &MoveOutcome) {
        // The robot's own report of the move (as Pepper's bridge acknowledges Done or Failed,
        // and its odometry tells how far it walked).
        let Some(d) = self.last else { return };
        let cmd = decision_move(&d);
        if out.collided {
            self.decider.note_move_failed(cmd, out.travelled_m as f32);
        } else {
            self.decider.note_move_done(cmd, out.travelled_m as f32);
        }
        self.decider.note_front_range(out.front);
    }
    fn begin(&mut self, front: Option<crate::nav::FreeSpace>) {
        self.decider.note_front_range(front);
    }
}

/// Scores the agent's decision on labelled stereo pairs (`*.left.png` with `*.right.png`
/// beside it): each sample is judged on its own (the decider is restarted), and the
/// decision's label ([`Decision::label`]) is the prediction.
pub struct AgentPipeline {
    perceiver: Perceiver,
    decider: Decider,
    frame: StereoFrame,
    last: Option<Decision>,
}

impl AgentPipeline {
    pub fn new(perceiver: Perceiver, decider: Decider) -> Self {
        let (w, h) = (
            perceiver.rig().width as usize,
            perceiver.rig().height as usize,
        );
        AgentPipeline {
            perceiver,
            decider,
            frame: StereoFrame::with_size(w, h),
            last: None,
        }
    }

    /// Decides on one pair.
    pub fn decide_pair(&mut self, left: &Rgb, right: &Rgb) -> Result<Decision, String> {
        self.frame.left.copy_from(left);
        self.frame.right.copy_from(right);
        self.decider.restart();
        let p = self
            .perceiver
            .perceive(&self.frame)
            .map_err(|e| e.to_string())?;
        let d = self.decider.decide(&p);
        self.last = Some(d);
        Ok(d)
    }
}

impl Pipeline for AgentPipeline {
    fn name(&self) -> &'static str {
        "agent"
    }
    fn explain(&self) -> Option<String> {
        let d = self.last?;
        let text = |name: &str, p: Probabilities| {
            format!(
                " [{name} L {:.2} S {:.2} R {:.2} B {:.2}]",
                p[0], p[1], p[2], p[3]
            )
        };
        let mut probs = self
            .perceiver
            .network_probs()
            .map_or(String::new(), |p| text("classifier", p));
        if let (true, Some(p)) = (self.perceiver.has_fusion(), self.perceiver.probs()) {
            probs += &text("fused", p);
        }
        Some(format!("{:?}: {}{probs}", d.action, d.reason))
    }
    fn predict(&mut self, sample: &Sample) -> Result<Probabilities, EvalError> {
        let missing = |what: &'static str| EvalError::missing(sample, what, "agent");
        let lp = sample
            .left
            .as_ref()
            .ok_or_else(|| missing("left image (*.left.png)"))?;
        let rp = sample
            .right
            .as_ref()
            .ok_or_else(|| missing("right image (*.right.png)"))?;
        let (l, r) = (read_rgb(lp)?, read_rgb(rp)?);
        let (w, h) = (
            self.perceiver.rig().width as usize,
            self.perceiver.rig().height as usize,
        );
        if l.size() != (w, h) || r.size() != (w, h) {
            return Err(EvalError::Sample {
                id: sample.id.clone(),
                reason: format!(
                    "pair is {}x{} / {}x{}, the agent is built for {w}x{h}",
                    l.width(),
                    l.height(),
                    r.width(),
                    r.height()
                ),
            });
        }
        let d = self
            .decide_pair(&l, &r)
            .map_err(|reason| EvalError::Sample {
                id: sample.id.clone(),
                reason,
            })?;
        let mut p = [0.0f32; 4];
        p[Label::ALL.iter().position(|&l| l == d.label()).unwrap_or(3)] = 1.0;
        Ok(p)
    }
}
