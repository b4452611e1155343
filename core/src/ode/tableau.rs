//! Butcher tableaus of the explicit Runge–Kutta methods timeless uses.

/// An explicit Runge–Kutta method: coefficients, optional embedded error estimate.
#[derive(Debug)]
pub struct Tableau {
    /// A human-readable name.
    pub name: &'static str,
    /// Strictly lower-triangular stage coefficients, row i has i entries.
    pub a: &'static [&'static [f64]],
    /// Solution weights.
    pub b: &'static [f64],
    /// Stage times as fractions of the step.
    pub c: &'static [f64],
    /// Weights of the error estimate (solution minus embedded solution), if any.
    pub e: Option<&'static [f64]>,
    /// First-same-as-last: the last stage is F at the new state.
    pub fsal: bool,
    /// Order of the solution.
    pub order: u32,
    /// Order of the embedded (error) solution, used by the step controller.
    pub error_order: u32,
}

impl Tableau {
    /// Number of stages.
    pub fn stages(&self) -> usize {
        self.b.len()
    }

    /// Whether stage `i`'s derivative influences the step's result (directly or via later stages).
    pub fn stage_matters(&self, i: usize) -> bool {
        self.b[i] != 0.0 || (i + 1..self.stages()).any(|j| self.a[j].get(i).copied().unwrap_or(0.0) != 0.0)
    }
}

/// Dormand–Prince 5(4), FSAL, with Hairer's 4th-order continuous extension.
pub static DOPRI5: Tableau = Tableau {
    name: "dopri5",
    a: &[
        &[],
        &[1.0 / 5.0],
        &[3.0 / 40.0, 9.0 / 40.0],
        &[44.0 / 45.0, -56.0 / 15.0, 32.0 / 9.0],
        &[19372.0 / 6561.0, -25360.0 / 2187.0, 64448.0 / 6561.0, -212.0 / 729.0],
        &[9017.0 / 3168.0, -355.0 / 33.0, 46732.0 / 5247.0, 49.0 / 176.0, -5103.0 / 18656.0],
        &[35.0 / 384.0, 0.0, 500.0 / 1113.0, 125.0 / 192.0, -2187.0 / 6784.0, 11.0 / 84.0],
    ],
    b: &[35.0 / 384.0, 0.0, 500.0 / 1113.0, 125.0 / 192.0, -2187.0 / 6784.0, 11.0 / 84.0, 0.0],
    c: &[0.0, 1.0 / 5.0, 3.0 / 10.0, 4.0 / 5.0, 8.0 / 9.0, 1.0, 1.0],
    e: Some(&[71.0 / 57600.0, 0.0, -71.0 / 16695.0, 71.0 / 1920.0, -17253.0 / 339200.0, 22.0 / 525.0, -1.0 / 40.0]),
    fsal: true,
    order: 5,
    error_order: 4,
};

/// The classical fourth-order Runge–Kutta method (fixed steps only).
pub static RK4: Tableau = Tableau {
    name: "rk4",
    a: &[&[], &[0.5], &[0.0, 0.5], &[0.0, 0.0, 1.0]],
    b: &[1.0 / 6.0, 1.0 / 3.0, 1.0 / 3.0, 1.0 / 6.0],
    c: &[0.0, 0.5, 0.5, 1.0],
    e: None,
    fsal: false,
    order: 4,
    error_order: 4,
};

/// Hairer's dense-output coefficients for [`DOPRI5`] (the `d` vector of `contd5`).
pub(crate) const DOPRI5_DENSE: [f64; 7] = [
    -12715105075.0 / 11282082432.0,
    0.0,
    87487479700.0 / 32700410799.0,
    -10690763975.0 / 1880347072.0,
    701980252875.0 / 199316789632.0,
    -1453857185.0 / 822651844.0,
    69997945.0 / 29380423.0,
];

#[cfg(test)]
mod tests {
    use super::*;

    fn check_consistency(t: &Tableau) {
        for (i, row) in t.a.iter().enumerate() {
            let s: f64 = row.iter().sum();
            assert!((s - t.c[i]).abs() < 1e-14, "{}: row {i} sums to {s}", t.name);
        }
        let bs: f64 = t.b.iter().sum();
        assert!((bs - 1.0).abs() < 1e-14);
        if let Some(e) = t.e {
            assert!(e.iter().sum::<f64>().abs() < 1e-14);
        }
    }

    #[test]
    fn tableaus_are_consistent() {
        check_consistency(&DOPRI5);
        check_consistency(&RK4);
    }
}
