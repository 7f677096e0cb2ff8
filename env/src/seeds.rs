//! Every random stream of the project, derived from an episode's seed in
//! this one place. Each stream is a ChaCha8 generator (portable and stable
//! across versions) of its own, so that drawing from one never shifts
//! another: the perception noise of a pipeline does not change when the
//! cell's camera noise is switched on, observing does not change what the
//! pipeline senses, and so on.
//!
//! The derivations are fixed (changing one changes every seeded result the
//! project has committed). Every stream of one seed is distinct (tested);
//! the emulator's stream is seeded with the deploy configuration's seed.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// The named streams of one episode's seed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Stream {
    /// The scenario: the random pile (`scenario::build_scenario`).
    Scenario,
    /// The pipeline's perception noise (Sec. VI-E, `NoiseModel`).
    Perception,
    /// The execution noise of a simulated cell (Sec. VI-E).
    Execution,
    /// The depth cameras' noise of a cell's own captures (a simulated cell
    /// and the emulated SR300s draw the same stream).
    Sensor,
    /// The simulated segmentation errors of a cell's masks.
    MaskErrors,
    /// The captures of a simulated cell's `observe` (a policy's
    /// observations), never the cell's own.
    Observation,
    /// Formerly `PackPlace-v0`'s scripted baseline captures (its scripted
    /// action is now the pipeline's own decision and draws nothing); kept
    /// so that no other stream's derivation moves.
    PlaceBaseline,
    /// The scripted baseline captures of the replaced `PackPrimitive-v0`
    /// (unused: `PackPrimitive-v1`'s scripted action is the pipeline's own
    /// decision and draws nothing); kept so that no other stream's
    /// derivation moves.
    PrimitiveBaseline,
    /// `PackMotion-v0`'s own stream (its observation noise).
    MotionEnv,
    /// The FRI robot emulator's fault and timing stream.
    Emulator,
    /// The send-time jitter of the realtime rehearsal's robot thread.
    RealtimeJitter,
}

/// The generator of stream `s` of `seed`.
pub fn rng(seed: u64, s: Stream) -> ChaCha8Rng {
    let with_stream = |k: u64| {
        let mut r = ChaCha8Rng::seed_from_u64(seed);
        r.set_stream(k);
        r
    };
    match s {
        Stream::Scenario => ChaCha8Rng::seed_from_u64(seed),
        // the emulator's own seed (a deploy config's `seed`, not an
        // episode's: its timing and fault stream)
        Stream::Emulator => ChaCha8Rng::seed_from_u64(seed),
        // stream 0 of the seed's key is the scenario's own (`seed_from_u64`
        // draws it): the perception noise had the pile's numbers until
        // 2026-12-17 (found by the distinctness test below)
        Stream::Perception => with_stream(4),
        Stream::Execution => with_stream(1),
        Stream::Sensor => with_stream(2),
        Stream::MaskErrors => with_stream(3),
        Stream::Observation => ChaCha8Rng::seed_from_u64(seed ^ 0x0B5E_4CE1_1000_0003),
        Stream::PlaceBaseline => ChaCha8Rng::seed_from_u64(seed ^ 0xBA5E_11E0_0000_0002),
        Stream::PrimitiveBaseline => ChaCha8Rng::seed_from_u64(seed ^ 0xBA5E_11E0_0000_0004),
        Stream::MotionEnv => ChaCha8Rng::seed_from_u64(seed ^ 0x5EED_0FCA_3E4A),
        Stream::RealtimeJitter => with_stream(5),
    }
}

/// The seed of environment `index` of a batch reset with `base`: `base +
/// index` (wrapping), so environment `i` of a batch is environment 0 of a
/// batch of one reset with `base + i`.
pub fn batch_seed(base: u64, index: usize) -> u64 {
    base.wrapping_add(index as u64)
}

/// The seed of episode `k` of an environment whose episode 0 was seeded with
/// `base` (SplitMix64 of base and k; episode 0 uses `base` itself). Used for
/// automatic resets, so that an environment's stream of episodes does not
/// depend on the batch it runs in.
pub fn episode_seed(base: u64, k: u64) -> u64 {
    if k == 0 {
        return base;
    }
    let mut z = base ^ k.wrapping_mul(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::Rng;

    #[test]
    fn streams_are_distinct_and_stable() {
        let all = [
            Stream::Scenario,
            Stream::Perception,
            Stream::Execution,
            Stream::Sensor,
            Stream::MaskErrors,
            Stream::Observation,
            Stream::PlaceBaseline,
            Stream::PrimitiveBaseline,
            Stream::MotionEnv,
            Stream::RealtimeJitter,
        ];
        let first: Vec<u64> = all.iter().map(|s| rng(7, *s).random()).collect();
        for i in 0..first.len() {
            for j in 0..i {
                assert_ne!(first[i], first[j], "{:?} = {:?}", all[i], all[j]);
            }
        }
        // the same seed gives the same stream, another seed another
        assert_eq!(rng(7, Stream::Sensor).random::<u64>(), first[3]);
        assert_ne!(rng(8, Stream::Sensor).random::<u64>(), first[3]);
        assert_eq!(batch_seed(u64::MAX, 1), 0);
    }
}
