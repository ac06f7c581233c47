"""Wind FMU: mean wind along X plus a seeded, bounded perturbation on all three axes."""
