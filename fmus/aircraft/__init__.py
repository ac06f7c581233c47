"""Aircraft FMU: 6-DoF rigid wing with four VTOL rotors and surface actuators (sections 2.2-2.3)."""
