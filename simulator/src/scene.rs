//! The rapier3d scene (placeholder until the lift check lands).
use crate::hand::{Joints, Part};
use crate::trial::{ContactReport, LiftReport, Offset, Simulator};

/// Dynamic check after closing.
pub fn lift_check(
    _sim: &Simulator,
    _off: Offset,
    _q: &Joints,
    _c: &[(Part, ContactReport)],
) -> LiftReport {
    LiftReport {
        held: false,
        slip_mm: 0.0,
        rotation_deg: 0.0,
        seconds: 0.0,
    }
}
