//! Odometry: relative motion between keyframes with a covariance from a motion model.
