"""`quadinv-mav sim --log` on a device that fails: the emulator flies on and says so at exit."""

from __future__ import annotations

import signal
import subprocess
import sys

import pytest

pytestmark = [pytest.mark.io, pytest.mark.slow]


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="needs /dev/full")
def test_a_log_that_cannot_be_written_is_reported_at_exit_with_code_1() -> None:
    proc = subprocess.Popen(
        [sys.executable, "-m", "sim_bridge", "--lockstep", "--no-gcs", "--api-port", "0",
         "--log", "/dev/full"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert proc.stderr is not None
        seen = []
        for line in proc.stderr:  # disarmed, it grants itself time and streams: writes fail
            seen.append(line)
            if "cannot write tlog" in line:
                break
        else:
            raise AssertionError("".join(seen))
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 1
    assert "sim: stopping" in out
    assert "sim: cannot write tlog /dev/full" in err and "records before it" in err
    assert "Traceback" not in err
