"""Progress a person can read: on a terminal, live bars with the rate and the ETA; in a
file or a pipe, the plain log lines; with --quiet, neither."""
import fcntl
import os
import pty
import re
import struct
import subprocess
import sys
import termios

from conftest import ROOT


def _run_in_a_terminal(args):
    """Run the CLI with stdout and stderr on a pseudo-terminal; return what it printed."""
    main, child = pty.openpty()
    fcntl.ioctl(child, termios.TIOCSWINSZ, struct.pack("HHHH", 40, 120, 0, 0))    # 40 rows, 120 columns
    proc = subprocess.Popen([sys.executable, "-m", "pipeline", *args], cwd=ROOT, stdin=subprocess.DEVNULL,
                            stdout=child, stderr=child, close_fds=True)
    os.close(child)
    chunks = []
    while True:
        try:
            data = os.read(main, 65536)
        except OSError:          # the child closed the terminal
            break
        if not data:
            break
        chunks.append(data)
    proc.wait(timeout=600)
    os.close(main)
    return proc.returncode, b"".join(chunks).decode(errors="replace")


def test_a_terminal_gets_live_bars_with_rate_and_eta(example_family, tmp_path):
    rc, text = _run_in_a_terminal(["run", str(example_family), "--out", str(tmp_path / "r"),
                                   "--set", "quality.beta=20000"])
    assert rc == 0, text[-2000:]
    assert re.search(r"counting: +\d+%\|", text), text[-3000:]          # a tqdm bar
    assert re.search(r"rows/s\]", text) and re.search(r"<\d\d:\d\d", text)   # its rate and ETA
    assert "[" in text and "report:" in text                            # the log's lines stay


def test_a_pipe_gets_the_plain_lines(example_family, tmp_path):
    proc = subprocess.run([sys.executable, "-m", "pipeline", "run", str(example_family), "--out",
                           str(tmp_path / "r"), "--set", "quality.beta=20000", "--set", "report.figures=false",
                           "--set", "physics.sag_model=plate"], cwd=ROOT, capture_output=True,
                          text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert not re.search(r"\d+%\|", proc.stderr)
    assert re.search(r"counting: rows [\d,]+/[\d,]+ \([\d,]+ rows/s, ETA \d+ s\)", proc.stderr)


def test_quiet_prints_no_bar_on_a_terminal(example_family, tmp_path):
    rc, text = _run_in_a_terminal(["run", str(example_family), "--out", str(tmp_path / "r"),
                                   "--set", "quality.beta=20000", "--set", "report.figures=false",
                                   "--set", "physics.sag_model=plate", "--quiet"])
    assert rc == 0
    assert not re.search(r"\d+%\|", text) and "report:" not in text
    assert "common grasp" in text


def _lines(monkeypatch, steps):
    """What an :class:`Every` logs for ``steps``: (seconds since the start, done, total)."""
    from pipeline.core import progress

    clock = iter([t for t, _, _ in steps])
    monkeypatch.setattr(progress.time, "perf_counter", lambda: next(clock))
    out, every = [], progress.Every(seconds=2.0)
    for _, done, total in steps:
        every(out.append, "pass", done, total, "parts")
    return out


def test_a_pass_done_at_once_logs_no_rate(monkeypatch):
    assert _lines(monkeypatch, [(5.0, 3, 3)]) == ["pass: parts 3/3"]


def test_a_slow_pass_logs_its_rate_to_two_digits(monkeypatch):
    got = _lines(monkeypatch, [(0.0, 0, 3), (40.0, 1, 3), (120.0, 3, 3)])
    assert got == ["pass: parts 1/3 (0.025 parts/s, ETA 80 s)", "pass: parts 3/3 (0.025 parts/s, ETA 0 s)"]
