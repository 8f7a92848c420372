//! Inverse-kinematics helpers and go-to-pose controllers (issue 4).
