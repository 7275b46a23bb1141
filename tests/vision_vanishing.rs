//! The consensus vanishing point's validity rule on drawn images whose vanishing point is known by
//! construction: every edge through it is drawn as the border of a filled polygon with a vertex
//! exactly there.
//!
//! Two lines always meet, so a point on two lines is only `unconfirmed` (a seed that the line stage
//! verifies through the corridor's width); a third line through the point makes it valid.

use agvd::vision::{
    CameraModel, CameraParams, GrayImage, VanishingParams, VanishingPointFinder, VanishingStatus,
};
use opencv::core::{Mat, Point, Scalar, Vector};
use opencv::imgproc;

const F: f64 = 500.0;
/// The vanishing point: the principal point of a level camera looking along the lines.
const VP: (i32, i32) = (320, 240);

fn camera() -> CameraModel {
    let base = CameraParams::default();
    CameraModel::new(&CameraParams {
        alpha_x_px_per_m: F / base.lambda_m,
        alpha_y_px_per_m: F / base.lambda_m,
        principal_x_px: f64::from(VP.0),
        principal_y_px: f64::from(VP.1),
        image_width_px: 640,
        image_height_px: 480,
        gamma_deg: 0.0,
        ..base
    })
    .expect("camera")
}

fn fill(img: &mut Mat, pts: &[(i32, i32)], value: f64) {
    let poly: Vector<Point> = pts.iter().map(|&(x, y)| Point::new(x, y)).collect();
    let polys: Vector<Vector<Point>> = std::iter::once(poly).collect();
    imgproc::fill_poly(
        img,
        &polys,
        Scalar::all(value),
        imgproc::LINE_AA,
        0,
        Point::new(0, 0),
    )
    .expect("fill");
}

/// A floor wedge from the vanishing point to the bottom corners (two lines through the point),
/// and frontal boxes above it (vertical and horizontal edges: the frame's other two directions);
/// with `third`, a band on the left wall whose two borders also run to the point.
fn scene(third: bool) -> GrayImage {
    let mut img =
        Mat::new_rows_cols_with_default(480, 640, opencv::core::CV_8UC1, Scalar::all(128.0))
            .expect("image");
    fill(&mut img, &[VP, (639, 479), (0, 479)], 60.0);
    if third {
        fill(&mut img, &[VP, (0, 300), (0, 380)], 200.0);
    }
    for (x0, y0, x1, y1, v) in [
        (100, 40, 180, 150, 220.0),
        (460, 30, 540, 160, 40.0),
        (250, 110, 390, 200, 200.0),
        (30, 60, 70, 200, 30.0),
        (580, 80, 620, 210, 210.0),
    ] {
        fill(&mut img, &[(x0, y0), (x1, y0), (x1, y1), (x0, y1)], v);
    }
    GrayImage::from_mat(&img).expect("gray")
}

#[test]
fn a_point_on_two_lines_is_unconfirmed_and_a_third_line_makes_it_valid() {
    let mut finder =
        VanishingPointFinder::new(&VanishingParams::default(), &camera()).expect("finder");
    let truth = nalgebra::Vector2::new(f64::from(VP.0), f64::from(VP.1));
    for (third, want) in [
        (false, VanishingStatus::Unconfirmed),
        (true, VanishingStatus::Valid),
    ] {
        finder.reset();
        let r = finder.find(&scene(third));
        let c = r.candidate.expect("a candidate");
        // The polygons' vertices are at the point, anti-aliased edges localise to a fraction of a
        // pixel, and the working image is 3/4 of the frame: within 1.5 px.
        let err = (c.pixel - truth).norm();
        assert_eq!(
            r.status, want,
            "third line {third}: {:?} at {:.1} px, {} lines",
            r.status, err, c.forward_lines
        );
        assert!(err < 1.5, "third line {third}: {err:.2} px off");
        assert_eq!(r.point.is_some(), want == VanishingStatus::Valid);
    }
}
