//! The stand-in for PX4 SITL and Gazebo: rigid-body dynamics of an assembled parcel drone, a
//! PX4-like controller cascade and estimator, the one-axis tuning rig, Ziegler–Nichols autotuning
//! and the gains-database build; and, in `sitl/`, the I/O layer that runs the simulated vehicle
//! over MAVLink with emitters for mocap (NatNet), batteries (DroneCAN over SLCAN) and an RTK base
//! (RTCM3). The daemon talks to it only over those protocols.
