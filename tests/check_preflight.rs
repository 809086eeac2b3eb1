//! The pre-flight estimates use the responses' own thresholds.

#[test]
fn the_pile_estimate_warns_below_the_height_the_repose_response_needs() {
    assert_eq!(
        calib::check::preflight::MIN_PILE_DIAMETERS,
        calib::dem::response::MIN_PILE_DIAMETERS
    );
}
