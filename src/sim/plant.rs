//! The robot plant: unicycle kinematics (paper eq. 1) and the identified angular-velocity dynamics (eq. 2), integrated finely.
