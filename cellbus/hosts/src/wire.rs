//! What the world's side and a host's gateway say to each other in a run across machines,
//! and its encoding. One message each way per phase of a tick, for all of the host's robots
//! at once: the answers of a phase (`Down::Answer`), the request to gather the robots'
//! replies (`Down::Collect`) and what came (`Up::Collected`). Samples go only to the host of
//! their robot; bids and bid sets go to every host (a cell's members may be anywhere).
//!
//! Encoded with `postcard` (serde, compact; an `f64` travels as its eight bytes, so every
//! value arrives with the bits it left with).

use protocol::msg::Bid;
use protocol::relay::RoundSet;
use protocol::tick::{ToRobot, ToWorld};
use serde::{Deserialize, Serialize};

/// The world's side -> a host's gateway.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Down {
    /// Publish `sets` to the host's cell members, then answer these robots (robot id, answer)
    /// and wake them; with `gather`, then gather the replies of the robots answered as a
    /// `Collect` would (one message fewer each phase, and no wait for it).
    Answer { sets: Vec<RoundSet>, answers: Vec<(u32, ToRobot)>, gather: Option<Gather> },
    /// Gather the robots' messages until every robot of `waiting` has sent one or `within_us`
    /// microseconds have passed (on the host's own clock), then say what came
    /// (`Up::Collected` with this `phase`).
    Collect { phase: u64, waiting: Vec<u32>, within_us: u64 },
    /// The run is over (every robot was told to stop): end.
    End,
    /// A `host-kill` fault: the host's robots and its daemon die at once (SIGKILL), as when
    /// the machine fails.
    Kill,
}

/// A gathering asked for with the answers: reply as to `Collect { phase, within_us }` for
/// the robots answered (the time counts from the message's arrival).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Gather {
    pub phase: u64,
    pub within_us: u64,
}

/// A host's gateway -> the world's side.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Up {
    /// What phase `phase`'s gathering took: every message a robot sent (None where it was no
    /// message of the protocol), the robots found gone with how long ago in microseconds,
    /// every bid the host's robots published since the last gathering, and how long the
    /// gathering waited for the robots, in microseconds (the world's side times the rest).
    Collected { phase: u64, messages: Vec<(u32, Option<ToWorld>)>, gone: Vec<(u32, u64)>, bids: Vec<Bid>, waited_us: u64 },
}

/// A message that cannot be read: another build's, or damaged.
#[derive(Debug, thiserror::Error)]
#[error("a host message this build cannot read ({0}): every machine needs the same gyreswarm build")]
pub struct WireError(#[from] postcard::Error);

/// The bytes of `message`.
pub fn encode<T: Serialize>(message: &T) -> Vec<u8> {
    // Every type here serialises (no maps with non-string keys, no unsized sequences).
    postcard::to_allocvec(message).unwrap_or_default()
}

/// The message in `bytes`.
pub fn decode<'a, T: Deserialize<'a>>(bytes: &'a [u8]) -> Result<T, WireError> {
    Ok(postcard::from_bytes(bytes)?)
}

#[cfg(test)]
mod tests {
    use super::*;
    use protocol::msg::{Command, Mode, Sample};
    use protocol::{CellId, RobotId};

    #[test]
    fn messages_arrive_with_every_bit_they_left_with() {
        let awkward = [f64::MIN_POSITIVE, -0.0, 1.0 / 3.0, f64::NAN, 6.02e23];
        let sample = Sample { robot: RobotId(7), tick: 41, t: 4.1, pos: [awkward[2], awkward[4]], flow: [awkward[0], awkward[1]] };
        let bid = Bid { robot: RobotId(7), cell: CellId(3), tick: 40, round: 4, distance: awkward[3] };
        let down = Down::Answer {
            sets: vec![RoundSet { cell: CellId(3), round: 4, bids: vec![bid] }],
            answers: vec![(7, ToRobot::Sample(sample)), (8, ToRobot::Go { tick: 40 }), (9, ToRobot::Stop)],
            gather: Some(Gather { phase: 3, within_us: 5_000_000 }),
        };
        let back: Down = decode(&encode(&down)).expect("decodes");
        let Down::Answer { sets, answers, gather } = &back else { panic!("{back:?}") };
        assert_eq!(*gather, Some(Gather { phase: 3, within_us: 5_000_000 }));
        assert_eq!(sets[0].bids[0].distance.to_bits(), awkward[3].to_bits(), "NaN's bits");
        assert!(matches!(answers[0], (7, ToRobot::Sample(s)) if s.flow[1].to_bits() == (-0.0f64).to_bits() && s.pos == sample.pos));
        let command = Command { robot: RobotId(7), tick: 41, mode: Mode::Leave, u: [0.1, -0.2] };
        let up = Up::Collected {
            phase: 9,
            messages: vec![(7, Some(ToWorld::Command(command))), (8, None), (9, Some(ToWorld::Hello { robot: RobotId(9), version: 3 }))],
            gone: vec![(10, 1500)],
            bids: vec![Bid { distance: awkward[2], ..bid }],
            waited_us: 812,
        };
        let bytes = encode(&up);
        assert_eq!(decode::<Up>(&bytes).expect("decodes"), up);
        let e = decode::<Up>(&bytes[..bytes.len() / 2]).expect_err("a cut message");
        assert!(e.to_string().contains("same gyreswarm build"), "{e}");
    }
}
