"""Controller FMU: traction guidance, fault detection and rotor recovery (section 3)."""
