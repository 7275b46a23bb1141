//! The consensus vanishing point on real photographs: the 51 York Urban development photos
//! (fixtures/york-urban, copied from ../shared/data/york-urban with their ground truth), with the
//! default configuration and only the camera's intrinsics given, exactly as `agvd eval-vp
//! fixtures/york-urban` runs it.
//!
//! The truth is the database's hand-labelled vanishing directions (Denis, Elder and Estrada, ECCV
//! 2008), independent of this code. The thresholds are issue 13's targets.

use std::path::Path;

use agvd::vision::VisionParams;
use agvd::vision::eval::{RIGHT_PX, WRONG_PX, evaluate, report, summarise};

#[test]
fn york_urban_development_photos() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/york-urban");
    let results = evaluate(
        &dir,
        &VisionParams::default(),
        Some(674.92),
        Some([307.55, 251.45]),
        None,
    )
    .expect("evaluate");
    println!("{}", report(&results));
    let t = summarise(&results);
    assert_eq!(t.photos, 51);
    assert_eq!(t.in_frame, 25);
    // Precision before recall: no valid estimate more than 20 px from the truth, on any photo.
    assert!(
        t.wrong.is_empty(),
        "valid but more than {WRONG_PX} px off: {:?}",
        t.wrong
    );
    // Accuracy of the valid estimates whose forward point is in the frame.
    let median = t.median_px.expect("some valid estimates");
    assert!(median <= 3.0, "median error {median:.2} px");
    // Recall: at least 22 of the 25 within 10 px.
    assert!(
        t.right_in_frame >= 22,
        "{} of {} within {RIGHT_PX} px",
        t.right_in_frame,
        t.in_frame
    );
    // The reported σ ranks right above wrong: over every candidate, valid or refused, the ones
    // more than 20 px off report a σ several times that of the ones within 10 px.
    let (right, wrong) = t.candidate_sigma_median;
    let (right, wrong) = (
        right.expect("right candidates"),
        wrong.expect("wrong candidates"),
    );
    assert!(
        wrong > 3.0 * right,
        "median σ {right:.1} px within {RIGHT_PX} px, {wrong:.1} px beyond {WRONG_PX} px"
    );
}
