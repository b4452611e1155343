//! Perception latency as a real pipeline has it: frames captured on a schedule, each taking a
//! random time to process, delivered in order (`fifo`) or only when no newer frame is ready first
//! (`freshest`, dropping the stale one).

use rand::Rng;
use rand_distr::{Distribution, Exp, LogNormal};

use crate::error::{CoreError, Result};
use crate::sim::intervals::IntervalDistribution;
use crate::sim::schedule::DueSample;

/// The processing time of one frame.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub enum LatencyDistribution {
    /// Always `L` seconds.
    Const(f64),
    /// U[a, b].
    Uniform(f64, f64),
    /// exp(N(ln median, σ²)): heavy-tailed, like real perception.
    Lognormal {
        /// The median (seconds).
        median: f64,
        /// σ of the underlying normal.
        sigma: f64,
    },
    /// Exponential with this mean.
    Exponential(f64),
    /// Resampled uniformly from measured latencies (seconds).
    Empirical(Vec<f64>),
}

fn bad(value: &str, why: &str) -> CoreError {
    CoreError::UnknownName {
        field: "latency-dist",
        value: format!("{value} ({why})"),
        expected: "const:L, uniform:a,b, lognormal:median,sigma, exponential:mean or empirical:FILE (seconds)",
    }
}

impl LatencyDistribution {
    /// Parses `const:L`, `uniform:a,b`, `lognormal:median,sigma`, `exponential:mean`; an
    /// `empirical:FILE` needs [`LatencyDistribution::empirical`] (core reads no files).
    pub fn parse(spec: &str) -> Result<Self> {
        let (kind, args) = spec.split_once(':').ok_or_else(|| bad(spec, "no `:`"))?;
        let numbers = || -> Result<Vec<f64>> {
            args.split(',').map(|v| v.trim().parse::<f64>().map_err(|_| bad(spec, "not a number"))).collect()
        };
        let dist = match (kind, numbers()) {
            ("const", Ok(v)) if v.len() == 1 => Self::Const(v[0]),
            ("uniform", Ok(v)) if v.len() == 2 => Self::Uniform(v[0], v[1]),
            ("lognormal", Ok(v)) if v.len() == 2 => Self::Lognormal { median: v[0], sigma: v[1] },
            ("exponential", Ok(v)) if v.len() == 1 => Self::Exponential(v[0]),
            ("empirical", _) => return Err(bad(spec, "read the file with LatencyDistribution::empirical")),
            _ => return Err(bad(spec, "wrong kind or number of values")),
        };
        dist.validate()?;
        Ok(dist)
    }

    /// The distribution of measured latencies (seconds), e.g. one CSV column.
    pub fn empirical(samples: Vec<f64>) -> Result<Self> {
        let dist = Self::Empirical(samples);
        dist.validate()?;
        Ok(dist)
    }

    /// Checks the parameters, naming the problem.
    pub fn validate(&self) -> Result<()> {
        let ok = |v: f64| v.is_finite() && v >= 0.0;
        let fine = match self {
            Self::Const(l) => ok(*l),
            Self::Uniform(a, b) => ok(*a) && ok(*b) && a <= b,
            Self::Lognormal { median, sigma } => ok(*median) && *median > 0.0 && ok(*sigma),
            Self::Exponential(mean) => ok(*mean) && *mean > 0.0,
            Self::Empirical(v) => !v.is_empty() && v.iter().all(|x| ok(*x)),
        };
        if fine {
            Ok(())
        } else {
            Err(bad(&format!("{self:?}"), "latencies must be finite and >= 0, a <= b, median and mean > 0"))
        }
    }

    /// One processing time.
    pub fn sample<R: Rng>(&self, rng: &mut R) -> f64 {
        match self {
            Self::Const(l) => *l,
            Self::Uniform(a, b) => a + (b - a) * rng.random::<f64>(),
            Self::Lognormal { median, sigma } => LogNormal::new(median.ln(), *sigma).expect("validated").sample(rng),
            Self::Exponential(mean) => Exp::new(1.0 / mean).expect("validated").sample(rng),
            Self::Empirical(v) => v[rng.random_range(0..v.len())],
        }
    }

    /// The flag spelling (empirical: its sample count).
    pub fn name(&self) -> String {
        match self {
            Self::Const(l) => format!("const:{l}"),
            Self::Uniform(a, b) => format!("uniform:{a},{b}"),
            Self::Lognormal { median, sigma } => format!("lognormal:{median},{sigma}"),
            Self::Exponential(mean) => format!("exponential:{mean}"),
            Self::Empirical(v) => format!("empirical:{} samples", v.len()),
        }
    }
}

/// Which processed frames are delivered.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum DeliveryPolicy {
    /// Every frame, in capture order (a fast frame waits for the slower one before it).
    Fifo,
    /// A frame still processing is dropped when a newer one is ready first.
    Freshest,
}

crate::named_enum!(DeliveryPolicy, "delivery" { Fifo => "fifo", Freshest => "freshest" });

/// How a perception pipeline delivers: capture schedule, processing latency, delivery policy.
#[derive(Debug, Clone, PartialEq)]
pub struct Pipeline {
    /// Capture intervals.
    pub capture: IntervalDistribution,
    /// Processing time per frame.
    pub latency: LatencyDistribution,
    /// Which frames are delivered.
    pub delivery: DeliveryPolicy,
}

/// A captured episode: the delivered frames (index = capture index) in delivery order, and how
/// many `freshest` dropped.
#[derive(Debug, Clone, PartialEq)]
pub struct Captured {
    /// The delivered frames: `sample_at` the capture time, `deliver_at` the delivery time.
    pub due: Vec<DueSample>,
    /// Frames dropped because a newer one was ready first.
    pub dropped: u64,
}

/// Frames captured `capture` apart from t = 0 while t < T, each processed for a draw of
/// `latency` (drawn in capture order), delivered by `policy` if delivery is before T.
pub fn draw_captures<R: Rng>(
    capture: &IntervalDistribution,
    latency: &LatencyDistribution,
    policy: DeliveryPolicy,
    horizon: f64,
    rng: &mut R,
) -> Captured {
    let end = horizon * (1.0 - 1e-9);
    let (mut t, mut frames) = (0.0, Vec::new());
    while t < end {
        let ready = t + latency.sample(rng);
        frames.push(DueSample { index: frames.len() as u64, sample_at: t, deliver_at: ready });
        t += capture.sample(rng);
    }
    let mut due: Vec<DueSample> = Vec::with_capacity(frames.len());
    let mut dropped = 0;
    match policy {
        DeliveryPolicy::Fifo => {
            let mut last = 0.0f64;
            for mut f in frames {
                f.deliver_at = f.deliver_at.max(last);
                last = f.deliver_at;
                due.push(f);
            }
        }
        DeliveryPolicy::Freshest => {
            // A frame is delivered unless a newer frame is ready no later than it.
            let mut earliest_newer = f64::INFINITY;
            let mut kept = Vec::with_capacity(frames.len());
            for f in frames.into_iter().rev() {
                if f.deliver_at < earliest_newer {
                    kept.push(f);
                } else {
                    dropped += 1;
                }
                earliest_newer = earliest_newer.min(f.deliver_at);
            }
            kept.reverse();
            due = kept;
        }
    }
    // A frame ready after T never arrives (it is not counted as dropped).
    due.retain(|d| d.deliver_at < end);
    Captured { due, dropped }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    fn rng(seed: u64) -> rand_chacha::ChaCha8Rng {
        rand_chacha::ChaCha8Rng::seed_from_u64(seed)
    }

    #[test]
    fn flags_parse_and_bad_ones_name_the_field() {
        assert_eq!(LatencyDistribution::parse("const:0.005").unwrap(), LatencyDistribution::Const(0.005));
        assert_eq!(
            LatencyDistribution::parse("lognormal:0.005,0.5").unwrap(),
            LatencyDistribution::Lognormal { median: 0.005, sigma: 0.5 }
        );
        for bad in ["gauss:1", "const", "uniform:0.2,0.1", "exponential:-1", "lognormal:0.005", "const:x"] {
            let err = LatencyDistribution::parse(bad).unwrap_err().to_string();
            assert!(err.contains("latency-dist"), "{bad}: {err}");
        }
    }

    #[test]
    fn lognormal_quantiles_match_the_distribution() {
        let d = LatencyDistribution::parse("lognormal:0.005,0.5").unwrap();
        let mut r = rng(1);
        let mut v: Vec<f64> = (0..20_000).map(|_| d.sample(&mut r)).collect();
        v.sort_by(f64::total_cmp);
        let q = |p: f64| v[(p * (v.len() - 1) as f64) as usize];
        // Median 5 ms; the 84th percentile is median·e^σ.
        assert!((q(0.5) / 0.005 - 1.0).abs() < 0.02, "{}", q(0.5));
        assert!((q(0.8413) / (0.005 * 0.5f64.exp()) - 1.0).abs() < 0.03, "{}", q(0.8413));
    }

    #[test]
    fn fifo_delivers_every_frame_in_order_and_freshest_never_an_older_after_a_newer() {
        let capture = IntervalDistribution::consistent(0.01).unwrap();
        // Latency up to 4 periods: several frames in flight.
        let latency = LatencyDistribution::Uniform(0.0, 0.04);
        let fifo = draw_captures(&capture, &latency, DeliveryPolicy::Fifo, 1.0, &mut rng(3));
        let fresh = draw_captures(&capture, &latency, DeliveryPolicy::Freshest, 1.0, &mut rng(3));
        assert!(fifo.due.windows(2).all(|w| w[0].index + 1 == w[1].index && w[0].deliver_at <= w[1].deliver_at));
        assert_eq!(fifo.dropped, 0);
        assert!(fresh.due.windows(2).all(|w| w[0].index < w[1].index && w[0].deliver_at < w[1].deliver_at));
        assert!(fresh.dropped > 10, "uniform latency over 4 periods drops frames: {}", fresh.dropped);
        // The same draws: every freshest frame is delivered when it is ready.
        assert!(fresh.due.iter().all(|d| d.deliver_at >= d.sample_at && d.deliver_at - d.sample_at <= 0.04));
        assert!(fifo.due.len() > fresh.due.len());
    }
}
