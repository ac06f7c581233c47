"""Tether FMU: lumped-mass tether between the ground station and the aircraft (section 2.1)."""
