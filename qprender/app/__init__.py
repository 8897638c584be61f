"""The application around the rendering core: run configurations and their schemas
(`.config`), what a configuration assembles (`.assembly`), the ``qprender``
command (`.cli`, one module per command group), the MCAP log (`.log`), its
figures (`.plots`), the simulated study (`.study`) and one call for each
from Python (`.entry`).

Importing `qprender` does not import this package (it needs pydantic, yaml, typer,
rich and mcap). Its entry points for Python users are `run()` and `run_study()`,
and `load_config()` to read a configuration and change it first::

    import qprender.app

    result = qprender.app.run("index_finger/grasp-force-space", duration=2.0)
    print(result.summary.torque_error_overall())
"""

from .config import Run, load_config
from .entry import RunResult, StudyReport, run, run_study

__all__ = ["Run", "RunResult", "StudyReport", "load_config", "run", "run_study"]
