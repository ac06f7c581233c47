"""Physics and FMU wrappers of the awes-cosim subsystems.

Every subpackage holds one FMU: the plain-numpy physics it wraps, its thin pythonfmu class
(``fmu.py``) and its data files. ``common`` holds what several FMUs share. Inside a built FMU this
package is bundled under a private module name (see ``orchestrator.build``), so all imports between
its modules are relative.
"""
