"""The UAV confrontation environment (PettingZoo ``ParallelEnv``) and its pure-numpy physics."""

from . import uav_confrontation_v0
from .config import UAVConfig, parse_env_overrides

__all__ = ["uav_confrontation_v0", "UAVConfig", "parse_env_overrides"]
