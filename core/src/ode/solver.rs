//! The explicit Runge–Kutta integration loop shared by every tableau and controller.

use super::{combine, scaled_squares, OdeSystem, PiController, StepControl, StepObserver, Tableau, Tolerances, DOPRI5};
use crate::error::{CoreError, Result};

/// A solver: a tableau combined with a step controller.
#[derive(Debug, Clone, Copy)]
pub struct SolveOptions {
    /// The Runge–Kutta method.
    pub tableau: &'static Tableau,
    /// How steps are chosen.
    pub control: StepControl,
}

impl SolveOptions {
    /// Adaptive Dopri5 with the given tolerances.
    pub fn dopri5(rtol: f64, atol: f64) -> Self {
        Self { tableau: &DOPRI5, control: StepControl::Adaptive(PiController::new(rtol, atol)) }
    }

    /// Adaptive Dopri5 at one of the named [`Tolerances`].
    pub fn dopri5_at(tol: Tolerances) -> Self {
        Self::dopri5(tol.rtol, tol.atol)
    }

    /// A fixed-step solve with `steps` equal steps.
    pub fn fixed(tableau: &'static Tableau, steps: usize) -> Self {
        Self { tableau, control: StepControl::Fixed { steps } }
    }
}

impl Default for SolveOptions {
    fn default() -> Self {
        Self::dopri5_at(Tolerances::LEARNING)
    }
}

/// What a solve did.
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub struct SolveStats {
    /// Accepted steps.
    pub accepted: usize,
    /// Rejected steps.
    pub rejected: usize,
    /// Right-hand-side evaluations.
    pub rhs_evals: usize,
}

/// Integrates `y` from `t0` to `t1 > t0` in place, reporting accepted steps to `observer`.
pub fn integrate<S, O>(
    sys: &mut S,
    opts: &SolveOptions,
    t0: f64,
    t1: f64,
    y: &mut [f64],
    observer: &mut O,
) -> Result<SolveStats>
where
    S: OdeSystem + ?Sized,
    O: StepObserver + ?Sized,
{
    integrate_in(&mut SolveBuffers::default(), sys, opts, t0, t1, y, observer)
}

/// [`integrate`] in `buffers`, which a caller keeps between solves so they are allocated once.
pub fn integrate_in<S, O>(
    buffers: &mut SolveBuffers,
    sys: &mut S,
    opts: &SolveOptions,
    t0: f64,
    t1: f64,
    y: &mut [f64],
    observer: &mut O,
) -> Result<SolveStats>
where
    S: OdeSystem + ?Sized,
    O: StepObserver + ?Sized,
{
    if !(t1 > t0) || !t0.is_finite() || !t1.is_finite() {
        return Err(CoreError::InvalidParameter { field: "t1", value: t1, reason: "must be finite and > t0" });
    }
    if y.len() != sys.dim() {
        return Err(CoreError::InvalidDimension {
            field: "y0",
            reason: format!("length {} but the system has dimension {}", y.len(), sys.dim()),
        });
    }
    crate::error::all_finite("y0", y)?;
    if opts.tableau.stages() > MAX_STAGES {
        return Err(CoreError::InvalidParameter {
            field: "tableau",
            value: opts.tableau.stages() as f64,
            reason: "at most 16 stages",
        });
    }
    buffers.prepare(opts.tableau, y);
    let solved = solve_in(sys, opts, t0, t1, observer, buffers);
    // The last accepted state, also when the solve stopped early.
    y.copy_from_slice(&buffers.y);
    solved
}

/// The solve on the workspace's state.
fn solve_in<S, O>(
    sys: &mut S,
    opts: &SolveOptions,
    t0: f64,
    t1: f64,
    observer: &mut O,
    ws: &mut SolveBuffers,
) -> Result<SolveStats>
where
    S: OdeSystem + ?Sized,
    O: StepObserver + ?Sized,
{
    match opts.control {
        StepControl::Fixed { steps } => {
            if steps == 0 {
                return Err(CoreError::InvalidDimension { field: "steps", reason: "must be at least 1".into() });
            }
            fixed_loop(sys, opts.tableau, steps, t0, t1, observer, ws)
        }
        StepControl::Adaptive(pi) => {
            pi.validate()?;
            let tab = opts.tableau;
            if tab.e.is_none() {
                return Err(CoreError::InvalidParameter {
                    field: "tableau",
                    value: f64::NAN,
                    reason: "adaptive control needs an embedded error estimate",
                });
            }
            adaptive_loop(sys, tab, &pi, t0, t1, observer, ws)
        }
    }
}

/// The state and stage buffers of a solve.
///
/// The solver owns its state, so an accepted step swaps two buffers instead of copying one.
/// Kept between solves (a policy step makes two, each with seven stage vectors of its size),
/// they are neither allocated nor zeroed again: every entry is written before it is read.
#[derive(Debug, Default, Clone)]
pub struct SolveBuffers {
    y: Vec<f64>,
    k: Vec<Vec<f64>>,
    stage: Vec<f64>,
    y_new: Vec<f64>,
    err: Vec<f64>,
}

impl SolveBuffers {
    /// Sizes the buffers for `tab` and a state like `y0`, which becomes the current state.
    fn prepare(&mut self, tab: &Tableau, y0: &[f64]) {
        let dim = y0.len();
        self.y.clear();
        self.y.extend_from_slice(y0);
        self.k.resize_with(tab.stages(), Vec::new);
        for v in self.k.iter_mut().chain([&mut self.stage, &mut self.y_new, &mut self.err]) {
            v.resize(dim, 0.0);
        }
    }

    /// Evaluates stages 1.. (stage 0 must already hold F(t, y)) and the new state.
    ///
    /// A stage's components past `sys.rhs_reads()` are left stale: only FSAL's last stage,
    /// the new state itself, needs them. Each entry that is summed is summed as before.
    fn step<S: OdeSystem + ?Sized>(&mut self, sys: &mut S, tab: &Tableau, t: f64, h: f64) {
        let y = &self.y[..];
        let (stages, reads) = (tab.stages(), sys.rhs_reads().min(y.len()));
        for i in 1..stages {
            let (done, rest) = self.k.split_at_mut(i);
            let len = if tab.fsal && i == stages - 1 { y.len() } else { reads };
            let terms = Weighted::new(h, tab.a[i], done.iter().map(|k| &k[..len]));
            combine(&mut self.stage[..len], Some(&y[..len]), terms.terms());
            sys.rhs(t + tab.c[i] * h, &self.stage, &mut rest[0]);
        }
        if tab.fsal {
            // The last stage was evaluated at the new state itself (and is complete).
            std::mem::swap(&mut self.y_new, &mut self.stage);
        } else {
            let terms = Weighted::new(h, tab.b, self.k.iter().map(|k| &k[..]));
            combine(&mut self.y_new, Some(y), terms.terms());
        }
    }

    /// The scaled RMS norm of the embedded error estimate.
    fn error_norm(&mut self, e: &[f64], h: f64, rtol: f64, atol: f64, components: usize) -> f64 {
        let y = &self.y[..];
        let components = components.min(y.len());
        let err = &mut self.err[..components];
        let terms = Weighted::new(h, e, self.k.iter().map(|k| &k[..components]));
        combine(err, None, terms.terms());
        let sum = scaled_squares(err, &y[..components], &self.y_new[..components], rtol, atol);
        (sum / components.max(1) as f64).sqrt()
    }
}

/// The most stages a tableau may have (Dopri5 has seven).
const MAX_STAGES: usize = 16;

/// The terms h·wᵢ·kᵢ with a nonzero weight (a tableau row's), on the stack: a solve makes
/// several per step.
struct Weighted<'k> {
    terms: [(f64, &'k [f64]); MAX_STAGES],
    len: usize,
}

impl<'k> Weighted<'k> {
    fn new(h: f64, w: &[f64], k: impl Iterator<Item = &'k [f64]>) -> Self {
        let mut terms = [(0.0, &[][..]); MAX_STAGES];
        let mut len = 0;
        for (wi, ki) in w.iter().zip(k) {
            if *wi != 0.0 {
                terms[len] = (h * wi, ki);
                len += 1;
            }
        }
        Self { terms, len }
    }

    fn terms(&self) -> &[(f64, &'k [f64])] {
        &self.terms[..self.len]
    }
}

#[allow(clippy::too_many_arguments)]
fn fixed_loop<S: OdeSystem + ?Sized, O: StepObserver + ?Sized>(
    sys: &mut S,
    tab: &Tableau,
    steps: usize,
    t0: f64,
    t1: f64,
    observer: &mut O,
    ws: &mut SolveBuffers,
) -> Result<SolveStats> {
    let h = (t1 - t0) / steps as f64;
    let mut stats = SolveStats::default();
    sys.rhs(t0, &ws.y, &mut ws.k[0]);
    stats.rhs_evals += 1;
    for s in 0..steps {
        let t = t0 + s as f64 * h;
        if s > 0 && !tab.fsal {
            sys.rhs(t, &ws.y, &mut ws.k[0]);
            stats.rhs_evals += 1;
        }
        ws.step(sys, tab, t, h);
        stats.rhs_evals += tab.stages() - 1;
        if !all_finite(&ws.y_new) {
            return Err(CoreError::Diverged { t: t + h });
        }
        observer.accept(t, h, &ws.y, &ws.y_new, &ws.k);
        std::mem::swap(&mut ws.y, &mut ws.y_new);
        if tab.fsal {
            ws.k.swap(0, tab.stages() - 1);
        }
        stats.accepted += 1;
    }
    Ok(stats)
}

#[allow(clippy::too_many_arguments)]
fn adaptive_loop<S: OdeSystem + ?Sized, O: StepObserver + ?Sized>(
    sys: &mut S,
    tab: &Tableau,
    pi: &PiController,
    t0: f64,
    t1: f64,
    observer: &mut O,
    ws: &mut SolveBuffers,
) -> Result<SolveStats> {
    let e = tab.e.expect("checked by the caller");
    let mut stats = SolveStats::default();
    sys.rhs(t0, &ws.y, &mut ws.k[0]);
    stats.rhs_evals += 1;
    let mut h = match pi.h0 {
        Some(h0) => h0,
        None => {
            stats.rhs_evals += 1;
            initial_step(sys, tab, pi, t0, ws)
        }
    }
    .min(pi.h_max)
    .min(t1 - t0);
    let mut t = t0;
    let mut err_prev = 1.0;
    let mut attempts = 0usize;
    // Treat a remainder this small as the end: it is below what f64 time can resolve.
    let t_eps = 1e-12 * t1.abs().max(1.0);
    while t1 - t > t_eps {
        if attempts >= pi.max_steps {
            return Err(CoreError::MaxStepsExceeded { max_steps: pi.max_steps, t });
        }
        attempts += 1;
        if h < pi.h_min {
            return Err(CoreError::StepSizeTooSmall { h, t });
        }
        let last = t + h >= t1 - t_eps;
        let h_try = if last { t1 - t } else { h };
        ws.step(sys, tab, t, h_try);
        stats.rhs_evals += tab.stages() - 1;
        let components = pi.norm_components.unwrap_or(ws.y.len());
        let err = ws.error_norm(e, h_try, pi.tol.rtol, pi.tol.atol, components);
        if err <= 1.0 && all_finite(&ws.y_new) {
            observer.accept(t, h_try, &ws.y, &ws.y_new, &ws.k);
            std::mem::swap(&mut ws.y, &mut ws.y_new);
            t = if last { t1 } else { t + h_try };
            stats.accepted += 1;
            if tab.fsal {
                ws.k.swap(0, tab.stages() - 1);
            } else {
                sys.rhs(t, &ws.y, &mut ws.k[0]);
                stats.rhs_evals += 1;
            }
            h = (h_try * pi.accept_factor(err, err_prev, tab.error_order)).min(pi.h_max);
            err_prev = err;
        } else {
            stats.rejected += 1;
            h = h_try * pi.reject_factor(err, tab.error_order);
        }
    }
    Ok(stats)
}

/// Hairer's initial step heuristic (one extra right-hand-side evaluation).
fn initial_step<S: OdeSystem + ?Sized>(
    sys: &mut S,
    tab: &Tableau,
    pi: &PiController,
    t0: f64,
    ws: &mut SolveBuffers,
) -> f64 {
    let y = &ws.y[..];
    let (rtol, atol) = (pi.tol.rtol, pi.tol.atol);
    let scaled = |v: &[f64]| -> f64 {
        let s: f64 = v.iter().zip(y).map(|(vi, yi)| (vi / (atol + rtol * yi.abs())).powi(2)).sum();
        (s / y.len().max(1) as f64).sqrt()
    };
    let d0 = scaled(y);
    let d1 = scaled(&ws.k[0]);
    let h0 = if d0 < 1e-5 || d1 < 1e-5 { 1e-6 } else { 0.01 * d0 / d1 };
    for (s, (yi, fi)) in ws.stage.iter_mut().zip(y.iter().zip(&ws.k[0])) {
        *s = yi + h0 * fi;
    }
    sys.rhs(t0 + h0, &ws.stage, &mut ws.y_new);
    let diff: Vec<f64> = ws.y_new.iter().zip(&ws.k[0]).map(|(a, b)| a - b).collect();
    let d2 = scaled(&diff) / h0;
    let order = tab.error_order as f64 + 1.0;
    let h1 = if d1.max(d2) <= 1e-15 { (h0 * 1e-3).max(1e-6) } else { (0.01 / d1.max(d2)).powf(1.0 / order) };
    (100.0 * h0).min(h1).max(pi.h_min)
}

/// Whether every entry is finite: one OR over all of them (it vectorises; `all` stops early
/// and does not), on a new state that is finite almost always.
fn all_finite(v: &[f64]) -> bool {
    !v.iter().fold(false, |bad, x| bad | !x.is_finite())
}
