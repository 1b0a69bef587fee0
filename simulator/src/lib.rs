//! A PX4-like vehicle and Droneport station simulator.
