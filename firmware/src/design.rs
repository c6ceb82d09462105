//! The shape of the designed coefficients: one [`Coefficients`] value holds every block's
//! immutable, designed part. The nominal values are generated into [`crate::coefficients`];
//! the controller ([`crate::controller`]) reads them and never changes them.

use crate::accel_loop::AccelCoeffs;
use crate::adaptation::AdaptationCoeffs;
use crate::error_observer::ObserverCoeffs;
use crate::integral::IntegralCoeffs;
use crate::lqg::LqgCoeffs;
use crate::reference_model::ReferenceCoeffs;

/// Every designed coefficient (immutable; the nominal set is [`crate::coefficients::COEFFICIENTS`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Coefficients {
    /// Sample period d (s).
    pub period_s: f32,
    /// Sample period d (us).
    pub period_us: u64,
    /// LQG for u1.
    pub lqg: LqgCoeffs,
    /// Reference model (7).
    pub reference: ReferenceCoeffs,
    /// Acceleration loop for u2.
    pub accel: AccelCoeffs,
    /// Error observer and training matrix.
    pub observer: ObserverCoeffs,
    /// Adaptation law (21).
    pub adaptation: AdaptationCoeffs,
    /// Integral baseline.
    pub integral: IntegralCoeffs,
}
