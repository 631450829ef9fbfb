//! Random streams. Every stream is derived from (seed, robot id, purpose) alone, so a robot's
//! noise does not depend on how many robots there are or in which order they are processed:
//! the same seed gives bit-identical runs in every mode.

use protocol::RobotId;
use rand::SeedableRng;
use rand_xoshiro::Xoshiro256PlusPlus;

/// The generator behind every stream.
pub type Stream = Xoshiro256PlusPlus;

/// What a stream is used for. The discriminants are part of the reproducibility contract.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Purpose {
    /// The robot's initial position.
    Initial = 1,
    /// The flow noise eta acting on the robot.
    FlowNoise = 2,
    /// Noise on the robot's measurement of the flow, one stream per tick (`stream_at`).
    Measurement = 3,
    /// Which robots a fault picks (the "robot" of the stream is the fault's index).
    Fault = 4,
    /// The synthetic tank record's measurement noise and spurious vectors (the "robot" of the
    /// stream is the frame's index).
    TankNoise = 5,
}

/// The stream for (seed, robot, purpose).
pub fn stream(seed: u64, robot: RobotId, purpose: Purpose) -> Stream {
    let key = splitmix64(splitmix64(splitmix64(seed) ^ u64::from(robot.0)) ^ purpose as u64);
    Stream::seed_from_u64(key)
}

/// The stream for (seed, robot, purpose) at control tick `tick`: for draws made at most once
/// a tick, which then do not depend on which earlier ticks drew.
pub fn stream_at(seed: u64, robot: RobotId, purpose: Purpose, tick: u64) -> Stream {
    let key = splitmix64(splitmix64(splitmix64(splitmix64(seed) ^ u64::from(robot.0)) ^ purpose as u64) ^ tick);
    Stream::seed_from_u64(key)
}

/// SplitMix64's finaliser: a bijective mix of 64 bits.
fn splitmix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::Rng;

    #[test]
    fn streams_are_reproducible_and_distinct() {
        let a = stream(7, RobotId(3), Purpose::FlowNoise).next_u64();
        assert_eq!(a, stream(7, RobotId(3), Purpose::FlowNoise).next_u64());
        assert_ne!(a, stream(7, RobotId(4), Purpose::FlowNoise).next_u64());
        assert_ne!(a, stream(8, RobotId(3), Purpose::FlowNoise).next_u64());
        assert_ne!(a, stream(7, RobotId(3), Purpose::Initial).next_u64());
    }
}
