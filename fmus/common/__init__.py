"""Physics and FMI helpers shared by several FMUs."""
