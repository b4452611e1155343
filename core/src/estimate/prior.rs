//! The model the filter runs before any is learned: integrated white noise. Each coordinate
//! the plant declares as the rate of another drives it (positioṅ = rate), every rate is a random
//! walk; with no such pairs every coordinate is a random walk. It knows nothing of the plant
//! but kinematics, which is why it can run from the first measurement.

use nalgebra::DMatrix;

use crate::error::{CoreError, Result};
use crate::model::AffineModel;

/// ẋ_pos = x_rate for each (pos, rate) in `rates`, every other ẋ = 0: an n-state, m-input model.
pub fn constant_velocity(n: usize, m: usize, rates: &[(usize, usize)]) -> Result<AffineModel> {
    let mut wx = DMatrix::zeros(n, n);
    for (pos, rate) in rates {
        if *pos >= n || *rate >= n || pos == rate {
            return Err(CoreError::InvalidDimension {
                field: "rates",
                reason: format!("({pos}, {rate}) is not a pair of distinct coordinates of a state of dimension {n}"),
            });
        }
        wx[(*pos, *rate)] = 1.0;
    }
    Ok(AffineModel::new(wx, DMatrix::zeros(n, m)))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::Dynamics;

    #[test]
    fn a_position_follows_its_rate() {
        let model = constant_velocity(2, 1, &[(0, 1)]).unwrap();
        let (x, u) = (DMatrix::from_column_slice(2, 1, &[0.5, -2.0]), DMatrix::from_element(1, 1, 3.0));
        let mut y = DMatrix::zeros(2, 1);
        model.forward(x.as_view(), u.as_view(), y.as_view_mut(), &mut []);
        assert_eq!(y.as_slice(), &[-2.0, 0.0]);
        assert!(constant_velocity(2, 1, &[(0, 2)]).is_err());
        assert!(constant_velocity(2, 1, &[(1, 1)]).is_err());
    }
}
