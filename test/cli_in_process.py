"""``delay-rl …`` run in the test's own process, returning what a subprocess run would.

A ``python -m delay_rl_ros.cli.main`` subprocess costs ~0.8 s on the 2-core CI machine (the
interpreter, numpy, numba's cache, the CLI's imports) before it reads its arguments; the
bad-input tests ran dozens of them to check one line on stderr and exit 2. ``main(argv)`` is
what the entry point runs (``sys.exit(main())``), prints its error to ``sys.stderr`` and returns
the exit code, so those tests call it here. Each family of them keeps one case in a real process
(named in the test), so the entry point itself stays covered. An exception ``main`` does not
handle propagates and fails the test, as its traceback on stderr would.
"""

from __future__ import annotations

import contextlib
import io
import subprocess
import sys

from delay_rl_ros.cli.main import main


def run_cli(*args: str, real_process: bool = False,
            timeout: float = 60) -> subprocess.CompletedProcess:
    """``delay-rl *args`` in-process (or, ``real_process``, as ``python -m`` the entry point):
    its exit code, stdout and stderr."""
    if real_process:
        return subprocess.run([sys.executable, "-m", "delay_rl_ros.cli.main", *args],
                              capture_output=True, text=True, timeout=timeout)
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main(list(args))
        except SystemExit as exc:  # argparse's usage errors exit 2, as the process would
            code = exc.code if isinstance(exc.code, int) else int(exc.code is not None)
    return subprocess.CompletedProcess(["delay-rl", *args], code, out.getvalue(),
                                       err.getvalue())
