//! An episode's samples as the transitions a learner regresses on: which u goes with which
//! x, and where ẋ labels come from when the plant gives none.

use crate::learner::{Derivatives, Method};
use crate::model::Transition;
use crate::sim::environment::Sample;

/// [`transitions`] for a learner whose models of ẋ take their labels from `derivatives`. Without
/// exact derivatives a model of ẋ sees what DT sees, (x_k, the command for x_k, x_{k+1}, h_k),
/// and its label is (x_{k+1} − x_k)/h_k (the finite-difference fit, and the start of trajectory
/// matching, which reads only x_next and h), at x_k or, for [`Derivatives::Midpoint`], at the
/// midpoint state; the last sample has no successor and is dropped. The coordinates `periodic`
/// marks are differenced the short way round, so a plant that reports wrapped angles gives the
/// same labels as one that does not.
pub fn transitions_with(
    samples: &[Sample],
    method: Method,
    derivatives: Derivatives,
    periodic: &[bool],
) -> Vec<Transition> {
    if derivatives == Derivatives::Exact || !method.fits_derivative() {
        return transitions(samples, method);
    }
    let pi = std::f64::consts::PI;
    let short_way = |i: usize, d: f64| match periodic.get(i) {
        Some(true) if d > pi => d - 2.0 * pi,
        Some(true) if d < -pi => d + 2.0 * pi,
        _ => d,
    };
    transitions(samples, Method::Dt)
        .into_iter()
        .filter(|tr| tr.h > 0.0)
        .map(|mut tr| {
            let change: Vec<f64> =
                tr.x_next.iter().zip(&tr.x).enumerate().map(|(i, (b, a))| short_way(i, b - a)).collect();
            tr.xdot = change.iter().map(|d| d / tr.h).collect();
            if derivatives == Derivatives::Midpoint {
                tr.x.iter_mut().zip(&change).for_each(|(x, d)| *x += 0.5 * d);
            }
            tr
        })
        .collect()
}

/// `items` relabelled with their one-step change x_{k+1} − x_k in place of ẋ: what one-step
/// DT's neural model fits, planned with as the map x_{k+1} = x_k + g(x_k, u_k) (no interval in
/// it: DT's model knows steps, not time).
pub fn one_step_changes(items: &[Transition]) -> Vec<Transition> {
    items
        .iter()
        .map(|tr| Transition { xdot: tr.x_next.iter().zip(&tr.x).map(|(b, a)| b - a).collect(), ..tr.clone() })
        .collect()
}

/// The samples as transitions; u is what the method regresses on. CT and CE fit ẋ(t) = f(x, u)
/// at the sample instant, so every sample is one (u: the control in effect then; the last one of
/// an episode has no successor and gets h = 0 and x_next = x, which they never read). DT fits
/// x_{k+1} = F x_k + G u_k, so it joins consecutive samples (u: the command computed for x_k).
pub fn transitions(samples: &[Sample], method: Method) -> Vec<Transition> {
    let successor = |k: usize| samples.get(k + 1);
    samples
        .iter()
        .enumerate()
        .filter_map(|(k, a)| {
            let (u, h, x_next) = match (method, successor(k)) {
                (Method::Dt, Some(b)) => (a.command.clone()?, b.t - a.t, b.x.clone()),
                (Method::Dt, None) => return None,
                (Method::Ct | Method::DtEuler | Method::Ce, Some(b)) => (a.u_applied.clone(), b.t - a.t, b.x.clone()),
                (Method::Ct | Method::DtEuler | Method::Ce, None) => (a.u_applied.clone(), 0.0, a.x.clone()),
            };
            Some(Transition { t: a.t, h, x: a.x.clone(), u, xdot: a.xdot.clone(), x_next })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn finite_difference_labels_pair_the_held_command_with_the_true_interval() {
        let sample = |t: f64, x: f64, command: f64| Sample {
            measured: None,
            index: 0,
            t,
            x: vec![x],
            u_applied: vec![9.0],
            xdot: vec![99.0],
            command: Some(vec![command]),
        };
        let samples = [sample(0.0, 1.0, 0.5), sample(0.02, 1.1, -0.5), sample(0.025, 1.0, 0.0)];
        let exact = transitions_with(&samples, Method::Ct, Derivatives::Exact, &[]);
        assert_eq!((exact.len(), exact[0].xdot[0], exact[0].u[0]), (3, 99.0, 9.0));
        let fd = transitions_with(&samples, Method::Ct, Derivatives::Fd, &[]);
        assert_eq!(fd.len(), 2, "the last sample has no successor");
        assert!((fd[0].xdot[0] - 0.1 / 0.02).abs() < 1e-12 && fd[0].u[0] == 0.5);
        assert!((fd[1].xdot[0] + 0.1 / 0.005).abs() < 1e-9 && fd[1].u[0] == -0.5);
        // One-step DT has no ẋ labels to replace.
        assert_eq!(transitions_with(&samples, Method::Dt, Derivatives::Fd, &[]), transitions(&samples, Method::Dt));
        // The midpoint label is the same quotient at (x_k + x_{k+1})/2.
        let mid = transitions_with(&samples, Method::Ct, Derivatives::Midpoint, &[]);
        assert_eq!((mid[0].xdot[0], mid[0].u[0], &mid[0].x_next), (fd[0].xdot[0], 0.5, &fd[0].x_next));
        assert!((mid[0].x[0] - 1.05).abs() < 1e-12 && (mid[1].x[0] - 1.05).abs() < 1e-12, "{mid:?}");
    }

    /// A wrapped angle crossing ±π is differenced the short way round: the labels are those of
    /// the unwrapped angle.
    #[test]
    fn periodic_coordinates_are_differenced_the_short_way_round() {
        let pi = std::f64::consts::PI;
        let sample = |t: f64, x: f64| Sample {
            measured: None,
            index: 0,
            t,
            x: vec![x],
            u_applied: vec![0.0],
            xdot: vec![0.0],
            command: Some(vec![0.0]),
        };
        let wrapped = [sample(0.0, pi - 0.05), sample(0.02, -pi + 0.05)];
        let unwrapped = [sample(0.0, pi - 0.05), sample(0.02, pi + 0.05)];
        for derivatives in [Derivatives::Fd, Derivatives::Midpoint] {
            let a = transitions_with(&wrapped, Method::Ct, derivatives, &[true]);
            let b = transitions_with(&unwrapped, Method::Ct, derivatives, &[true]);
            assert!((a[0].xdot[0] - 5.0).abs() < 1e-9 && (a[0].xdot[0] - b[0].xdot[0]).abs() < 1e-9, "{a:?}");
            assert!((a[0].x[0] - b[0].x[0]).abs() < 1e-12);
        }
        // Not marked periodic: the raw difference.
        assert!(transitions_with(&wrapped, Method::Ct, Derivatives::Fd, &[false])[0].xdot[0] < -300.0);
    }
}

/// The mean of the positive intervals h in `items` (DT's observed step), else `nominal`.
pub(crate) fn observed_interval(items: &[Transition], nominal: f64) -> f64 {
    let (sum, count) = items.iter().filter(|t| t.h > 0.0).fold((0.0, 0usize), |(s, c), t| (s + t.h, c + 1));
    if count > 0 {
        sum / count as f64
    } else {
        nominal
    }
}
