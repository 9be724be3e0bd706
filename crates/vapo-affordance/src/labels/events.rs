//! Interaction events from the recorded gripper command: a close starts an interaction at the
//! TCP position, the next open ends it at the release position.

use super::config::GraspCheck;
use super::recording::Recording;
use vapo_sim::math::Point3;

/// One open-to-closed transition of the gripper command.
#[derive(Clone, Debug, PartialEq)]
pub struct Close {
    /// First frame commanded closed.
    pub frame: usize,
    pub tcp: Point3<f64>,
    pub verdict: Verdict,
}

/// Whether a close passed the delta-t check.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Verdict {
    Accepted,
    /// The fingers met: nothing between them (a free-space close or a miss).
    FullyClosed {
        frame: usize,
        width: f64,
    },
    /// The fingers never closed onto anything.
    FullyOpen {
        frame: usize,
        width: f64,
    },
    /// The gripper was opened again before the check window ended.
    ReopenedEarly {
        frame: usize,
    },
    /// The episode ended before the check window did.
    EpisodeEnded,
}

/// An accepted grasp and, once the gripper opens again, its release.
#[derive(Clone, Debug, PartialEq)]
pub struct Interaction {
    pub grasp_frame: usize,
    pub grasp_point: Point3<f64>,
    pub release: Option<Release>,
}

#[derive(Clone, Debug, PartialEq)]
pub struct Release {
    /// First frame commanded open after the grasp.
    pub frame: usize,
    /// The TCP position there, where the object was put down; None when the object slipped
    /// out before (with the check on: the fingers met while still commanded closed), so where
    /// it lies is unknown.
    pub point: Option<Point3<f64>>,
}

/// Every close of an episode and the interactions made of the accepted ones.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Events {
    pub closes: Vec<Close>,
    pub interactions: Vec<Interaction>,
}

impl Events {
    pub fn accepted(&self) -> usize {
        self.interactions.len()
    }

    pub fn rejected(&self) -> usize {
        self.closes.len() - self.interactions.len()
    }
}

/// Finds the closes and releases of one episode. The state starts from the first frame's
/// command, so an episode that begins closed has no grasp to release; nothing carries over
/// from earlier episodes.
pub fn detect_events(recording: &Recording, check: &GraspCheck) -> Events {
    let frames = recording.frames;
    let mut events = Events::default();
    let mut holding = false;
    let mut slipped = false;
    for t in 1..frames.len() {
        let (was_closed, closed) = (
            frames[t - 1].robot.gripper_closed,
            frames[t].robot.gripper_closed,
        );
        if closed && !was_closed {
            let verdict = check_grasp(recording, t, check);
            if verdict == Verdict::Accepted {
                events.interactions.push(Interaction {
                    grasp_frame: t,
                    grasp_point: recording.tcp_position(t),
                    release: None,
                });
                holding = true;
                slipped = false;
            }
            events.closes.push(Close {
                frame: t,
                tcp: recording.tcp_position(t),
                verdict,
            });
        } else if !closed && was_closed && holding {
            let interaction = events
                .interactions
                .last_mut()
                .expect("holding implies an interaction");
            interaction.release = Some(Release {
                frame: t,
                point: (!slipped).then(|| recording.tcp_position(t)),
            });
            holding = false;
        } else if closed && holding && check.enabled {
            slipped |= frames[t].robot.gripper_width <= check.closed_width_m;
        }
    }
    events
}

/// The paper's delta-t check for the close at frame `close`.
fn check_grasp(recording: &Recording, close: usize, check: &GraspCheck) -> Verdict {
    if !check.enabled {
        return Verdict::Accepted;
    }
    let frames = recording.frames;
    let window = close + check.settle_frames..close + check.settle_frames + check.hold_frames;
    // The command must stay closed from the close through the window.
    let until_window_end = &frames[close..window.end.min(frames.len())];
    if let Some(open) = until_window_end
        .iter()
        .position(|f| !f.robot.gripper_closed)
    {
        return Verdict::ReopenedEarly {
            frame: close + open,
        };
    }
    if window.end > frames.len() {
        return Verdict::EpisodeEnded;
    }
    for t in window {
        let width = frames[t].robot.gripper_width;
        if width <= check.closed_width_m {
            return Verdict::FullyClosed { frame: t, width };
        }
        if width >= check.open_width_m {
            return Verdict::FullyOpen { frame: t, width };
        }
    }
    Verdict::Accepted
}
