//! Closed-form expected cost of an affine state feedback (Van Loan's block exponential).

use nalgebra::{DMatrix, DVector};

use super::LqrTask;

/// E[J] of u = Kx over [0, T] with x0 ~ N(0, I), applied continuously.
pub fn linear_policy_cost(task: &LqrTask, k: &DMatrix<f64>) -> f64 {
    affine_policy_cost(task, k, &DVector::zeros(task.m()))
}

/// E[J] of u = Kx + k0 over [0, T] with x0 ~ N(0, I), applied continuously.
///
/// The state is augmented with a constant 1 so the affine term is linear; then
/// J = tr(P Σ0) with P = ∫₀ᵀ e^{Fᵀt} Qc e^{Ft} dt = E22ᵀ E12, E = exp([[-Fᵀ, Qc], [0, F]]·T)
/// (Van Loan 1978), evaluated on a short sub-interval and doubled (see [`gramian_integral`]).
/// Returns +∞ when the closed loop overflows.
pub fn affine_policy_cost(task: &LqrTask, k: &DMatrix<f64>, k0: &DVector<f64>) -> f64 {
    let n = task.n();
    let d = n + 1;
    let mut f = DMatrix::zeros(d, d);
    f.view_mut((0, 0), (n, n)).copy_from(&(&task.a + &task.b * k));
    f.view_mut((0, n), (n, 1)).copy_from(&(&task.b * k0));
    let mut qc = DMatrix::zeros(d, d);
    let rk = &task.r * k;
    let rk0 = &task.r * k0;
    qc.view_mut((0, 0), (n, n)).copy_from(&(&task.q + k.transpose() * &rk));
    let cross = k.transpose() * &rk0;
    qc.view_mut((0, n), (n, 1)).copy_from(&cross);
    qc.view_mut((n, 0), (1, n)).copy_from(&cross.transpose());
    qc[(n, n)] = k0.dot(&rk0);
    let p = gramian_integral(&f, &qc, task.horizon);
    // Σ0 = diag(I_n, 1): the augmented constant is deterministic.
    let cost = p.trace();
    if cost.is_finite() {
        cost
    } else {
        f64::INFINITY
    }
}

/// ∫₀ᵀ e^{Fᵀt} Qc e^{Ft} dt, numerically stable for stiff or fast closed loops.
///
/// Van Loan's block exponential over the whole horizon cancels catastrophically when
/// ‖F‖T is large (e^{+‖F‖T} meets e^{−‖F‖T}). So it is applied on h = T/2^k with ‖F‖h ≤ 1/2,
/// then doubled k times: P(2h) = P(h) + Φ(h)ᵀP(h)Φ(h), Φ(2h) = Φ(h)², a sum of PSD terms.
pub(crate) fn gramian_integral(f: &DMatrix<f64>, qc: &DMatrix<f64>, horizon: f64) -> DMatrix<f64> {
    let d = f.nrows();
    let norm = f.column_iter().map(|c| c.abs().sum()).fold(0.0, f64::max);
    let mut k = 0u32;
    while norm * horizon / 2f64.powi(k as i32) > 0.5 && k < 60 {
        k += 1;
    }
    let h = horizon / 2f64.powi(k as i32);
    let mut block = DMatrix::zeros(2 * d, 2 * d);
    block.view_mut((0, 0), (d, d)).copy_from(&(-f.transpose()));
    block.view_mut((0, d), (d, d)).copy_from(qc);
    block.view_mut((d, d), (d, d)).copy_from(f);
    let e = (block * h).exp();
    let mut phi = e.view((d, d), (d, d)).into_owned();
    let mut p = phi.transpose() * e.view((0, d), (d, d));
    for _ in 0..k {
        p = &p + phi.transpose() * &p * &phi;
        phi = &phi * &phi;
    }
    p
}

/// E[J] of the sampled-data loop u = K x(t_k) held over consecutive intervals of length `h`
/// (the last one clipped at T), x0 ~ N(0, I): what a consistent-dt environment measures.
///
/// Per interval the exact cost matrix is Qd = ∫₀ʰ e^{Mᵀs} diag(Q, R) e^{Ms} ds with
/// M = [[A, B], [0, 0]], so J = tr P₀ with P_k = [I; K]ᵀQd[I; K] + Φ_clᵀP_{k+1}Φ_cl.
pub fn sampled_data_cost(task: &LqrTask, k: &DMatrix<f64>, h: f64) -> crate::error::Result<f64> {
    crate::error::positive("h", h)?;
    let (n, m) = (task.n(), task.m());
    let horizon = task.horizon;
    let full = ((horizon / h) + 1e-9).floor() as usize;
    let rest = horizon - full as f64 * h;
    let mut lengths = vec![h; full];
    if rest > 1e-9 * horizon {
        lengths.push(rest);
    }
    let mut mm = DMatrix::zeros(n + m, n + m);
    mm.view_mut((0, 0), (n, n)).copy_from(&task.a);
    mm.view_mut((0, n), (n, m)).copy_from(&task.b);
    let mut w = DMatrix::zeros(n + m, n + m);
    w.view_mut((0, 0), (n, n)).copy_from(&task.q);
    w.view_mut((n, n), (m, m)).copy_from(&task.r);
    let mut lift = DMatrix::zeros(n + m, n);
    lift.view_mut((0, 0), (n, n)).copy_from(&DMatrix::identity(n, n));
    lift.view_mut((n, 0), (m, n)).copy_from(k);
    let per_interval = |len: f64| -> crate::error::Result<(DMatrix<f64>, DMatrix<f64>)> {
        let step = super::ZohStep::new(task, len)?;
        let phi_cl = &step.phi + &step.gamma * k;
        let cost = lift.transpose() * gramian_integral(&mm, &w, len) * &lift;
        Ok((phi_cl, cost))
    };
    let regular = per_interval(h)?;
    let mut p = DMatrix::zeros(n, n);
    for &len in lengths.iter().rev() {
        let (phi_cl, cost) = if len == h { regular.clone() } else { per_interval(len)? };
        p = cost + phi_cl.transpose() * p * phi_cl;
    }
    let j = p.trace();
    Ok(if j.is_finite() { j } else { f64::INFINITY })
}
