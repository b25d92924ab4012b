"""Environment for running the product's nodes as processes on an isolated DDS domain.

Used by ``delay-rl bringup`` and by the tests: a fresh ``ROS_DOMAIN_ID``, discovery limited to
localhost, the fast-discovery Fast DDS profile, and ``AMENT_PREFIX_PATH`` for the ROS wheels.

The domains one process hands out go round 1..232 from a random start, so no two of its
environments share a domain until it has handed out all 232. Drawn independently, two of the
~300 DDS tests of one CI run share a domain about once per run, and a node of the earlier one
that is still going (or another process's loop) mixes its messages into the later one's:
CI saw a sim's /joint_states interleaved with a 20 ms stream six seconds ahead.
"""

from __future__ import annotations

import os
import random
import sys
from pathlib import Path

PACKAGE_ROOT = Path(__file__).resolve().parent
DOMAIN_IDS = 232  # Fast DDS's default port mapping allows domains 0..232; 0 is ROS's default
DOMAIN_SLICE_VAR = "DELAY_RL_DOMAIN_SLICE"


def domain_round() -> list[int]:
    """The domains this process hands out: 1..232, or only the slice ``k/n`` named by
    ``DELAY_RL_DOMAIN_SLICE`` (the domains d with (d - 1) mod n = k), so that n test workers
    running side by side never draw the same domain (``test/conftest.py`` sets it per worker)."""
    spec = os.environ.get(DOMAIN_SLICE_VAR, "")
    if not spec:
        return list(range(1, DOMAIN_IDS + 1))
    try:
        k, n = (int(part) for part in spec.split("/"))
        if not 0 <= k < n <= DOMAIN_IDS:
            raise ValueError
    except ValueError:
        raise ValueError(f"{DOMAIN_SLICE_VAR}={spec!r}: expected k/n with 0 <= k < n <= "
                         f"{DOMAIN_IDS}") from None
    return [d for d in range(1, DOMAIN_IDS + 1) if (d - 1) % n == k]


_round: list[int] = []
_next_index = 0


def fresh_domain_id() -> int:
    """The next domain of this process's round over ``domain_round()`` (from a random start)."""
    global _round, _next_index
    domains = domain_round()
    if domains != _round:
        _round, _next_index = domains, random.randrange(len(domains))
    domain = _round[_next_index]
    _next_index = (_next_index + 1) % len(_round)
    return domain


def fast_discovery_profile() -> Path | None:
    """The Fast DDS profile from the source tree or the installed share/ folder."""
    candidates = [PACKAGE_ROOT.parent / "config" / "fastdds_fast_discovery.xml"]
    try:
        from ament_index_python.packages import get_package_share_directory

        candidates.append(Path(get_package_share_directory("delay_rl_ros"))
                          / "config" / "fastdds_fast_discovery.xml")
    except Exception:  # noqa: BLE001 - not installed through colcon: the source tree copy serves
        pass
    return next((p for p in candidates if p.is_file()), None)


def isolated_ros_env(domain_id: int | None = None, base: dict | None = None) -> dict[str, str]:
    """A copy of ``base`` (default ``os.environ``) set up for an isolated local DDS domain."""
    env = dict(os.environ if base is None else base)
    env["ROS_DOMAIN_ID"] = str(fresh_domain_id() if domain_id is None else domain_id)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env.setdefault("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
    prefix = str(Path(sys.prefix))
    paths = [p for p in env.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    if prefix not in paths:
        env["AMENT_PREFIX_PATH"] = os.pathsep.join([*paths, prefix])
    profile = fast_discovery_profile()
    if profile is not None:
        env.setdefault("FASTRTPS_DEFAULT_PROFILES_FILE", str(profile))
    env["PYTHONUNBUFFERED"] = "1"
    return env
