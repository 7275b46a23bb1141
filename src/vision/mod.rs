//! Vision: camera model, frame sources, Lucas–Kanade lateral flow, Hough perspective lines and the corridor renderer.
