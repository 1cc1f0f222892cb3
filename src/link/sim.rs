//! A simulated Pepper base for `navcam robot-sim` and tests: a move takes as long as Pepper
//! needs at its default speeds ([`MoveCmd::pepper_duration`]), divided by a speed factor so
//! tests can run faster than real time.

use super::robot::{Motor, MotorPoll};
use crate::nav::MoveCmd;
use crate::wire::RefuseReason;

/// A [`Motor`] that is a timer.
#[derive(Clone, Debug)]
pub struct SimMotor {
    speed_factor: f64,
    /// End time of the running move.
    end_us: Option<u64>,
}

impl SimMotor {
    /// `speed_factor` 1.0 is real Pepper speed; 10.0 makes every move ten times shorter.
    pub fn new(speed_factor: f64) -> SimMotor {
        SimMotor {
            speed_factor: if speed_factor.is_finite() && speed_factor > 0.0 {
                speed_factor
            } else {
                1.0
            },
            end_us: None,
        }
    }

    /// How long `cmd` takes in this simulation, in microseconds.
    pub fn duration_us(&self, cmd: MoveCmd) -> u64 {
        (cmd.pepper_duration().as_secs_f64() * 1e6 / self.speed_factor).round() as u64
    }

    /// The end time of the running move, if one runs.
    pub fn running(&self) -> Option<u64> {
        self.end_us
    }
}

impl Motor for SimMotor {
    fn start(&mut self, now_us: u64, cmd: MoveCmd) -> Result<(), RefuseReason> {
        self.end_us = Some(now_us + self.duration_us(cmd));
        Ok(())
    }

    fn stop(&mut self, _now_us: u64) {
        self.end_us = None;
    }

    fn poll(&mut self, now_us: u64) -> MotorPoll {
        match self.end_us {
            Some(end) if now_us >= end => {
                self.end_us = None;
                MotorPoll::Finished(Ok(()))
            }
            Some(_) => MotorPoll::Running,
            None => MotorPoll::Idle,
        }
    }

    fn next_change_us(&self) -> Option<u64> {
        self.end_us
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn moves_take_pepper_time_over_the_speed_factor() {
        let cmd = MoveCmd::new(30, 350).unwrap();
        let real = SimMotor::new(1.0).duration_us(cmd);
        assert_eq!(real, ((30f64.to_radians() + 1.0) * 1e6).round() as u64);
        let mut m = SimMotor::new(10.0);
        m.start(1000, cmd).unwrap();
        let end = 1000 + (real as f64 / 10.0).round() as u64;
        assert_eq!(m.next_change_us(), Some(end));
        assert_eq!(m.poll(end - 1), MotorPoll::Running);
        assert_eq!(m.poll(end), MotorPoll::Finished(Ok(())));
        assert_eq!(m.poll(end + 1), MotorPoll::Idle);
    }
}
