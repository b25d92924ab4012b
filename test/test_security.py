"""Security facts of the pinned wheels (issue 9, "Security"), kept true by a test: the Fast DDS
of the wheels has no DDS-Security, so SROS2 enclaves fail loudly here; stacks are isolated by
default (own random domain, discovery limited to localhost). docs/RELIABILITY.md explains."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from delay_rl_ros.ros_env import isolated_ros_env

PROBE = """
import rclpy
rclpy.init(args=['--ros-args', '--enclave', '/probe'])
try:
    rclpy.create_node('security_probe')
    print('NODE CREATED')
except Exception as exc:
    print('REFUSED:', ' '.join(str(exc).split()))
"""


def _fastrtps_library() -> Path:
    lib = Path(sys.prefix) / "lib"
    found = sorted(lib.glob("libfastrtps.so.*")) or sorted(lib.rglob("libfastrtps.so*"))
    assert found, f"no libfastrtps in {lib}"
    return found[-1]


def test_the_pinned_fast_dds_has_no_security_plugins():
    data = _fastrtps_library().read_bytes()
    # the names DDS-Security's builtin plugins are selected by (dds.sec.auth.plugin = ...)
    for name in (b"builtin.PKI-DH", b"builtin.AES-GCM-GMAC", b"builtin.Access-Permissions",
                 b"dds.sec.auth"):
        assert name not in data, name


def test_an_sros2_enclave_is_refused_by_the_rmw_with_a_reason(tmp_path):
    enclave = tmp_path / "keystore" / "enclaves" / "probe"
    enclave.mkdir(parents=True)
    for name in ("identity_ca.cert.pem", "cert.pem", "key.pem", "permissions_ca.cert.pem",
                 "governance.p7s", "permissions.p7s"):
        (enclave / name).write_text("placeholder\n")
    env = isolated_ros_env() | {"ROS_SECURITY_KEYSTORE": str(tmp_path / "keystore"),
                                "ROS_SECURITY_ENABLE": "true",
                                "ROS_SECURITY_STRATEGY": "Enforce"}
    out = subprocess.run([sys.executable, "-c", PROBE], env=env, capture_output=True,
                         text=True, timeout=60).stdout
    assert "REFUSED:" in out and "doesn't have the security libraries" in out, out


def test_stacks_are_isolated_by_default():
    env = isolated_ros_env(base={})
    assert env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    assert 1 <= int(env["ROS_DOMAIN_ID"]) <= 232
    assert len({isolated_ros_env(base={})["ROS_DOMAIN_ID"] for _ in range(20)}) > 1
