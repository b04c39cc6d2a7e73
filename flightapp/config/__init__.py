"""Typed configuration: config and mission YAML files (format_version 1), `--set` overrides, errors.

    from flightapp.config import load_mission
    mission = load_mission("missions/paper_experiment.yaml", ["bar.mass=2.0"])
    params, gains, m_hat = mission.system_params(), mission.gains(), mission.m_hat()

See docs/config.md for the format.
"""

from flightapp.config.errors import ConfigError, ConfigIssue
from flightapp.config.loader import Mission, load_mission
from flightapp.config.overrides import Override, parse_override
from flightapp.config.schema import FORMAT_VERSION, MissionConfig, SystemConfig

__all__ = [
    "FORMAT_VERSION",
    "ConfigError",
    "ConfigIssue",
    "Mission",
    "MissionConfig",
    "Override",
    "SystemConfig",
    "load_mission",
    "parse_override",
]
