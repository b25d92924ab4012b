"""``skip_without_netns()``: the tests that need network namespaces skip, with the reason,
where they cannot be made (not root, no ``ip``, no veth support)."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

import pytest

from delay_rl_ros.netns import NetnsUnavailableError


@contextlib.contextmanager
def skip_without_netns() -> Iterator[None]:
    """Skip the test (its reason: the error) if the block cannot make network namespaces."""
    try:
        yield
    except NetnsUnavailableError as exc:
        pytest.skip(f"network namespaces cannot be made here: {exc}")
