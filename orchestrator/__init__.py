"""awes-cosim master: system structures, the co-simulation algorithm, scenarios, results, CLI.

The Python API mirrors the command line::

    from orchestrator import simulate
    result = simulate(wind=12.0, fault="rudder-stuck", fault_time=35.0, stop_time=70.0)
    result.results["aircraft.z"], result.summary["fault_detected_time_s"]
"""

__version__ = "0.1.0"

from .simulation import RunOptions, RunResult, simulate

__all__ = ["RunOptions", "RunResult", "__version__", "simulate"]
