"""The command line's progress: tqdm bars on a terminal, a plain line every few seconds per stage
anywhere else (a log must not fill with hundreds of bar redraws)."""
import io
import subprocess
import sys

from panocomp.engine.progress import LOG_INTERVAL_S, Progress, TqdmListener, progress_line


class FakeClock:
    def __init__(self):
        self.now = 0.0

    def __call__(self):
        return self.now


class Terminal(io.StringIO):
    def isatty(self):
        return True


def run_stages(listener, clock, steps=300, seconds=30.0):
    """Two stages interleaved, ``steps`` updates each over ``seconds`` of (fake) time."""
    progress = Progress(listener)
    track, light = progress.sub("track"), progress.sub("light")
    for i in range(1, steps + 1):
        clock.now = seconds * i / steps
        track.update(i, steps, "tracking")
        light.update(i, steps)
    listener.close()


def test_not_a_terminal_prints_a_line_every_few_seconds_per_stage():
    clock, out = FakeClock(), io.StringIO()
    run_stages(TqdmListener(stream=out, clock=clock), clock)
    lines = out.getvalue().splitlines()
    track = [ln for ln in lines if ln.startswith("track:")]
    light = [ln for ln in lines if ln.startswith("light:")]
    # 30 s at one line per 5 s: the first, one per interval, and the last
    expected = 30.0 / LOG_INTERVAL_S + 1
    assert expected <= len(track) <= expected + 1 and len(light) == len(track)
    assert len(lines) == len(track) + len(light)
    assert track[0] == "track: 0 % (1/300) tracking"
    assert track[-1] == "track: 100 % (300/300) tracking" and light[-1] == "light: 100 % (300/300)"
    assert "\r" not in out.getvalue() and "\x1b" not in out.getvalue()


def test_a_stage_that_restarts_logs_again_and_quiet_prints_nothing():
    clock, out = FakeClock(), io.StringIO()
    listener = TqdmListener(stream=out, clock=clock)
    for _ in range(2):
        listener("probes", 0, 4, "")
        listener("probes", 4, 4, "done")
    assert out.getvalue().splitlines() == ["probes: 0 % (0/4)", "probes: 100 % (4/4) done"] * 2
    quiet = io.StringIO()
    run_stages(TqdmListener(disable=True, stream=quiet, clock=clock), clock)
    assert quiet.getvalue() == ""


def test_a_terminal_gets_tqdm_bars():
    clock, out = FakeClock(), Terminal()
    run_stages(TqdmListener(stream=out, clock=clock), clock, steps=20)
    text = out.getvalue()
    assert "\r" in text and "track" in text and "tracking" in text


def test_progress_line_formats():
    assert progress_line("track", 120, 300, "tracking") == "track: 40 % (120/300) tracking"
    assert progress_line("", 0.5, 2) == "working: 25 % (0.5/2)"
    assert progress_line("scan", 7, 0) == "scan: 7/0"


def test_the_cli_logs_lines_when_stderr_is_a_file(tmp_path):
    """`panocomp synth` with stderr redirected: a few progress lines, no bar redraws."""
    r = subprocess.run([sys.executable, "-m", "panocomp.app", "synth", str(tmp_path / "s"),
                        "--frames", "4", "--width", "64", "--env-width", "16", "--samples", "1"],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "\r" not in r.stderr
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert lines and all("%" in ln or "/" in ln for ln in lines)
    assert len(lines) < 20
