//! The sonar posture estimate: lateral offset and heading from the side transducer pairs S0/S15 and S7/S8.
