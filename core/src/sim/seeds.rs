//! Every random stream of a run, derived in one place from (seed, stream, episode, index).
//!
//! A node or an in-process experiment never seeds an RNG by hand: it names the stream it
//! draws from. The streams are independent of process timing and of retries, so a retried
//! episode draws exactly what the first attempt drew.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::estimate::Sensor;

/// The named random streams.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Stream {
    /// The plant's initial state x0 of an episode.
    InitialState,
    /// Perception's delivery intervals and drops of an episode.
    Schedule,
    /// The controller's exploration noise for one observation.
    Exploration,
    /// Perception's measurement noise on one observed state.
    ObservationNoise,
}

impl Stream {
    fn tag(self) -> u64 {
        match self {
            Self::InitialState => 0x7830_5f73_7461_7465,
            Self::Schedule => 0x7363_6865_6475_6c65,
            Self::Exploration => 0x6578_706c_6f72_6521,
            Self::ObservationNoise => 0x6f62_735f_6e6f_6973,
        }
    }
}

/// SplitMix64's finaliser: a bijective mix, so distinct inputs never collide.
fn mix(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// The RNG of `stream` for (seed, episode, index); `index` is 0 for per-episode streams.
pub fn rng(seed: u64, stream: Stream, episode: u64, index: u64) -> ChaCha8Rng {
    let key = mix(mix(mix(seed ^ stream.tag()).wrapping_add(episode)).wrapping_add(index));
    ChaCha8Rng::seed_from_u64(key)
}

/// The seed robot `robot` of a fleet draws its episodes from: robot 0 keeps `seed` (a fleet
/// of one is the single robot, draw for draw), robot i > 0 gets an independent mix of both.
pub fn robot_seed(seed: u64, robot: u64) -> u64 {
    const ROBOT: u64 = 0x726f_626f_745f_6964;
    if robot == 0 {
        seed
    } else {
        mix(mix(seed ^ ROBOT).wrapping_add(robot))
    }
}

/// x0 of an episode: a draw of the task's distribution from the initial-state stream of (seed, episode).
pub fn initial_state(seed: u64, episode: u64, dist: &crate::sim::task::InitialDistribution) -> Vec<f64> {
    dist.sample(&mut rng(seed, Stream::InitialState, episode, 0))
}

/// Adds exploration noise N(0, std²) to every entry of `u`, from the exploration stream of
/// (seed, episode, observation index).
pub fn add_exploration(u: &mut [f64], std: f64, seed: u64, episode: u64, index: u64) {
    use rand_distr::{Distribution, StandardNormal};
    if std > 0.0 {
        let mut rng = rng(seed, Stream::Exploration, episode, index);
        for v in u {
            let z: f64 = StandardNormal.sample(&mut rng);
            *v += std * z;
        }
    }
}

/// Adds N(0, std²) measurement noise to an observed state x, from the named stream
/// (perception's seed, episode, observation index): the same in process and in perception.
pub fn add_observation_noise(x: &mut [f64], std: f64, seed: u64, episode: u64, index: u64) {
    use rand_distr::{Distribution, StandardNormal};
    if std > 0.0 {
        let mut rng = rng(seed, Stream::ObservationNoise, episode, index);
        for v in x {
            let z: f64 = StandardNormal.sample(&mut rng);
            *v += std * z;
        }
    }
}

/// A sensor's y of the state x for observation `index` of `episode`, from the observation-noise
/// stream of `seed`.
///
/// One standard normal is drawn per measured coordinate, in order, and none at all when
/// every σ is 0; so the full sensor with one σ draws exactly what [`add_observation_noise`] draws.
pub fn measure(sensor: &Sensor, x: &[f64], seed: u64, episode: u64, index: u64) -> Vec<f64> {
    use rand_distr::{Distribution, StandardNormal};
    let mut y: Vec<f64> = sensor.measured().iter().map(|i| x[*i]).collect();
    if sensor.sigma().iter().any(|s| *s > 0.0) {
        let mut rng = rng(seed, Stream::ObservationNoise, episode, index);
        for (v, s) in y.iter_mut().zip(sensor.sigma()) {
            let z: f64 = StandardNormal.sample(&mut rng);
            *v += s * z;
        }
    }
    y
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::Rng;

    #[test]
    fn the_full_sensor_draws_what_the_scalar_noise_drew() {
        let x = [0.3, -1.2, 2.0, 0.0];
        for sigma in [0.0, 0.01, 0.1] {
            let mut old = x.to_vec();
            add_observation_noise(&mut old, sigma, 11, 3, 42);
            let y = measure(&Sensor::full(4, sigma).unwrap(), &x, 11, 3, 42);
            assert_eq!(y, old, "σ = {sigma}");
        }
    }

    #[test]
    fn a_partial_sensor_measures_its_coordinates_with_their_own_noise() {
        let s = Sensor::new(4, vec![0, 2], vec![0.0, 1e-3], vec![]).unwrap();
        let y = measure(&s, &[1.0, 5.0, 2.0, 7.0], 1, 0, 0);
        assert_eq!(y.len(), 2);
        assert_eq!(y[0], 1.0, "σ = 0 leaves the coordinate exact");
        assert!((y[1] - 2.0).abs() < 1e-2 && y[1] != 2.0);
    }

    #[test]
    fn streams_are_reproducible_and_distinct() {
        let draw = |s, e, k| rng(7, s, e, k).random::<u64>();
        assert_eq!(draw(Stream::Schedule, 3, 0), draw(Stream::Schedule, 3, 0));
        let all = [
            draw(Stream::Schedule, 3, 0),
            draw(Stream::InitialState, 3, 0),
            draw(Stream::Exploration, 3, 0),
            draw(Stream::Schedule, 4, 0),
            draw(Stream::Exploration, 3, 1),
            rng(8, Stream::Schedule, 3, 0).random::<u64>(),
        ];
        let robots: Vec<u64> = (0..64).map(|r| robot_seed(7, r)).collect();
        assert_eq!(robots[0], 7, "robot 0 is the single robot");
        assert!(robots.iter().enumerate().all(|(i, a)| robots[..i].iter().all(|b| a != b)));
        for i in 0..all.len() {
            for j in 0..i {
                assert_ne!(all[i], all[j], "streams {i} and {j} coincide");
            }
        }
    }
}
