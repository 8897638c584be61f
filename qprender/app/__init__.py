"""The application around the rendering core: run configurations and their schemas
(:mod:`.config`), what a configuration assembles (:mod:`.assembly`), the ``qprender``
command (:mod:`.cli`, one module per command group), the MCAP log (:mod:`.log`), its
figures (:mod:`.plots`) and the simulated study (:mod:`.study`).

Importing :mod:`qprender` does not import this package (it needs pydantic, yaml, typer,
rich and mcap). Its entry point for Python users is :func:`load_config`::

    from qprender.app import load_config
    run = load_config("devices/index_finger/configs/grasp-force-space.yaml")
"""

from .config import Run, load_config

__all__ = ["Run", "load_config"]
