//! The solver against closed forms: matrix-exponential solutions and convergence orders.

use nalgebra::{DMatrix, DVector};
use timeless_core::ode::{
    integrate, DenseTrajectory, NoObserver, OdeSystem, PiController, SolveOptions, StepControl, DOPRI5, RK4,
};
use timeless_core::CoreError;

/// y' = My.
struct Linear(DMatrix<f64>);

impl OdeSystem for Linear {
    fn dim(&self) -> usize {
        self.0.nrows()
    }
    fn rhs(&mut self, _t: f64, y: &[f64], dydt: &mut [f64]) {
        let out = &self.0 * DVector::from_column_slice(y);
        dydt.copy_from_slice(out.as_slice());
    }
}

fn system() -> (Linear, Vec<f64>) {
    let m = DMatrix::from_row_slice(3, 3, &[-0.5, 2.0, 0.0, -2.0, -0.5, 0.3, 0.1, 0.0, 0.4]);
    (Linear(m), vec![1.0, -0.5, 0.25])
}

fn exact(sys: &Linear, y0: &[f64], t: f64) -> DVector<f64> {
    (&sys.0 * t).exp() * DVector::from_column_slice(y0)
}

fn max_error(a: &[f64], b: &DVector<f64>) -> f64 {
    a.iter().zip(b.iter()).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max)
}

#[test]
fn adaptive_dopri5_meets_its_tolerance() {
    for &rtol in &[1e-4, 1e-6, 1e-8, 1e-10] {
        let (mut sys, y0) = system();
        let mut y = y0.clone();
        let stats =
            integrate(&mut sys, &SolveOptions::dopri5(rtol, rtol * 1e-2), 0.0, 2.0, &mut y, &mut NoObserver).unwrap();
        let err = max_error(&y, &exact(&sys, &y0, 2.0));
        assert!(err < 20.0 * rtol, "rtol {rtol}: error {err}");
        assert!(stats.accepted > 0 && stats.rhs_evals >= 6 * stats.accepted);
    }
}

#[test]
fn tighter_tolerance_takes_more_steps() {
    let (mut sys, y0) = system();
    let mut steps = Vec::new();
    for &rtol in &[1e-4, 1e-8] {
        let mut y = y0.clone();
        steps.push(
            integrate(&mut sys, &SolveOptions::dopri5(rtol, 1e-12), 0.0, 2.0, &mut y, &mut NoObserver)
                .unwrap()
                .accepted,
        );
    }
    assert!(steps[1] > 3 * steps[0], "{steps:?}");
}

fn observed_order(tableau: &'static timeless_core::ode::Tableau) -> f64 {
    let (mut sys, y0) = system();
    let truth = exact(&sys, &y0, 2.0);
    let errors: Vec<f64> = [10usize, 20, 40]
        .iter()
        .map(|&steps| {
            let mut y = y0.clone();
            integrate(&mut sys, &SolveOptions::fixed(tableau, steps), 0.0, 2.0, &mut y, &mut NoObserver).unwrap();
            max_error(&y, &truth)
        })
        .collect();
    ((errors[0] / errors[1]).log2() + (errors[1] / errors[2]).log2()) / 2.0
}

#[test]
fn dopri5_fixed_step_order_is_five() {
    let p = observed_order(&DOPRI5);
    assert!((p - 5.0).abs() < 0.35, "observed order {p}");
}

#[test]
fn rk4_order_is_four() {
    let p = observed_order(&RK4);
    assert!((p - 4.0).abs() < 0.3, "observed order {p}");
}

#[test]
fn dense_output_interpolates_within_tolerance() {
    let (mut sys, y0) = system();
    let mut y = y0.clone();
    let mut dense = DenseTrajectory::new(3);
    integrate(&mut sys, &SolveOptions::dopri5(1e-9, 1e-11), 0.0, 2.0, &mut y, &mut dense).unwrap();
    let mut out = vec![0.0; 3];
    for i in 0..=50 {
        let t = 2.0 * i as f64 / 50.0;
        dense.eval(t, &mut out);
        let err = max_error(&out, &exact(&sys, &y0, t));
        assert!(err < 1e-7, "t = {t}: error {err}");
    }
    assert_eq!(dense.span(), Some((0.0, 2.0)));
}

#[test]
fn exceeding_max_steps_is_a_typed_error() {
    let (mut sys, y0) = system();
    let mut pi = PiController::new(1e-12, 1e-14);
    pi.max_steps = 5;
    let opts = SolveOptions { tableau: &DOPRI5, control: StepControl::Adaptive(pi) };
    let mut y = y0;
    let err = integrate(&mut sys, &opts, 0.0, 2.0, &mut y, &mut NoObserver).unwrap_err();
    assert!(matches!(err, CoreError::MaxStepsExceeded { max_steps: 5, .. }), "{err:?}");
}

#[test]
fn bad_solver_input_is_a_typed_error() {
    let (mut sys, y0) = system();
    let mut y = y0.clone();
    assert!(matches!(
        integrate(&mut sys, &SolveOptions::dopri5(-1.0, 1e-8), 0.0, 1.0, &mut y, &mut NoObserver),
        Err(CoreError::InvalidParameter { field: "rtol", .. })
    ));
    assert!(integrate(&mut sys, &SolveOptions::default(), 1.0, 0.0, &mut y, &mut NoObserver).is_err());
    let mut short = vec![1.0];
    assert!(matches!(
        integrate(&mut sys, &SolveOptions::default(), 0.0, 1.0, &mut short, &mut NoObserver),
        Err(CoreError::InvalidDimension { field: "y0", .. })
    ));
    let mut nan = vec![f64::NAN, 0.0, 0.0];
    assert!(matches!(
        integrate(&mut sys, &SolveOptions::default(), 0.0, 1.0, &mut nan, &mut NoObserver),
        Err(CoreError::NonFinite { .. })
    ));
    assert!(integrate(&mut sys, &SolveOptions::fixed(&RK4, 0), 0.0, 1.0, &mut y, &mut NoObserver).is_err());
    assert!(integrate(
        &mut sys,
        &SolveOptions { tableau: &RK4, control: StepControl::default() },
        0.0,
        1.0,
        &mut y,
        &mut NoObserver
    )
    .is_err());
}

#[test]
fn a_diverging_system_is_a_typed_error_not_a_hang() {
    /// y' = y², which blows up at t = 1 from y0 = 1.
    struct Blowup;
    impl OdeSystem for Blowup {
        fn dim(&self) -> usize {
            1
        }
        fn rhs(&mut self, _t: f64, y: &[f64], dydt: &mut [f64]) {
            dydt[0] = y[0] * y[0];
        }
    }
    let mut y = vec![1.0];
    let err = integrate(&mut Blowup, &SolveOptions::default(), 0.0, 2.0, &mut y, &mut NoObserver).unwrap_err();
    assert!(matches!(err, CoreError::StepSizeTooSmall { .. } | CoreError::MaxStepsExceeded { .. }), "{err:?}");
}
