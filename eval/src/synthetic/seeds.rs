//! Independent random streams of a scenario. Each part of the simulation draws from its own
//! ChaCha8 stream, seeded by hashing the user's seed with the stream's tag (SplitMix64
//! finaliser), so changing how one part uses randomness (e.g. more IMU error terms, another
//! image size) leaves every other part unchanged.

/// A random stream of the simulation.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stream {
    /// World building: layout of doors, posters, trees, cars, textures.
    World,
    /// The walk: gait, cadence, holding.
    Walk,
    /// The phone's IMU errors.
    Imu,
    /// The phone's camera stream: clock residual, frame and exposure jitter.
    Camera,
    /// Errors of the map (COLMAP export): pose drift and noise, intrinsics, keypoints.
    Mapping,
    /// The unknown frame of the map (`world_from_colmap`).
    Similarity,
    /// Sensor noise of the rendered images.
    Render,
}

impl Stream {
    fn tag(self) -> u64 {
        match self {
            Stream::World => 1,
            Stream::Walk => 2,
            Stream::Imu => 3,
            Stream::Camera => 4,
            Stream::Mapping => 5,
            Stream::Similarity => 6,
            Stream::Render => 7,
        }
    }
}

/// SplitMix64 finaliser: a bijective mix of 64 bits.
fn mix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The seed of `stream` for the user's `seed`.
pub fn stream_seed(seed: u64, stream: Stream) -> u64 {
    mix(mix(seed) ^ mix(stream.tag().wrapping_mul(0xD6E8_FEB8_6659_FD93)))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn streams_differ_from_each_other_and_from_the_raw_seed() {
        let all = [
            Stream::World,
            Stream::Walk,
            Stream::Imu,
            Stream::Camera,
            Stream::Mapping,
            Stream::Similarity,
            Stream::Render,
        ];
        for seed in [0u64, 1, 2, u64::MAX] {
            let seeds: Vec<u64> = all.iter().map(|s| stream_seed(seed, *s)).collect();
            for (i, a) in seeds.iter().enumerate() {
                assert_ne!(*a, seed);
                for b in &seeds[i + 1..] {
                    assert_ne!(a, b);
                }
            }
        }
        assert_ne!(stream_seed(1, Stream::Walk), stream_seed(2, Stream::Walk));
    }
}
