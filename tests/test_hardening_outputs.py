"""The second hardening round, outputs and signals: outputs that are not plain files, file modes,
Ctrl-C and SIGTERM, negative numbers in e-notation, and output folders left behind.

Each test runs the command line as a user would and looks at the exit code, the one stderr line
and the files (content and mode) before and after."""

import gc
import os
import signal
import stat
import subprocess
import sys
import time
import weakref

import numpy as np
import pytest

from gdmp_jax.cli import main


@pytest.fixture()
def demo_csv(tmp_path, insertion_demo):
    name = tmp_path / "demo.csv"
    np.savetxt(name, np.column_stack([insertion_demo.t, insertion_demo.y]), delimiter=",", header="t,x,y,z",
               comments="")
    return name


def sample(demo_csv, output, capsys, delta="0.006"):
    code = main(["sample", str(demo_csv), "--delta", delta, "-o", str(output)])
    out, err = capsys.readouterr()
    return code, out, err


def test_a_link_is_written_through_and_kept(tmp_path, demo_csv, capsys):
    target = tmp_path / "samples.csv"
    target.write_text("stale\n")
    link = tmp_path / "link.csv"
    link.symlink_to(target.name)
    assert sample(demo_csv, link, capsys)[0] == 0
    assert link.is_symlink() and os.readlink(link) == target.name
    assert target.read_text().startswith("t,s,x,y,z\n")
    dangling = tmp_path / "dangling.csv"
    dangling.symlink_to("new.csv")
    assert sample(demo_csv, dangling, capsys)[0] == 0
    assert dangling.is_symlink() and (tmp_path / "new.csv").read_text() == target.read_text()


def test_a_device_and_a_pipe_are_written_into_never_replaced(tmp_path, demo_csv, capsys):
    before = os.stat("/dev/null")
    assert sample(demo_csv, "/dev/null", capsys)[0] == 0
    after = os.stat("/dev/null")
    assert stat.S_ISCHR(after.st_mode) and (after.st_ino, after.st_rdev) == (before.st_ino, before.st_rdev)
    fifo = tmp_path / "pipe.csv"
    os.mkfifo(fifo)
    reader = subprocess.Popen(["cat", str(fifo)], stdout=subprocess.PIPE)
    assert sample(demo_csv, fifo, capsys)[0] == 0
    piped = reader.communicate(timeout=60)[0].decode()
    assert stat.S_ISFIFO(os.stat(fifo).st_mode)
    assert sample(demo_csv, tmp_path / "plain.csv", capsys)[0] == 0
    assert piped == (tmp_path / "plain.csv").read_text()


def test_dash_is_standard_output_for_text_and_refused_for_a_model(tmp_path, demo_csv, capsys):
    code, out, err = sample(demo_csv, "-", capsys)
    assert sample(demo_csv, tmp_path / "plain.csv", capsys)[0] == 0
    assert code == 0 and out == (tmp_path / "plain.csv").read_text()
    assert "count:" in err and not (tmp_path / "-").exists() and not os.path.exists("-")
    code = main(["fit", str(demo_csv), "--delta", "0.006", "-o", "-"])
    out, err = capsys.readouterr()
    assert code == 2 and out == "" and err.count("\n") == 1 and "binary" in err


def test_new_files_follow_the_umask_and_replaced_files_keep_their_mode(tmp_path, demo_csv, capsys):
    previous = os.umask(0o027)
    try:
        assert sample(demo_csv, tmp_path / "new.csv", capsys)[0] == 0
        assert stat.S_IMODE(os.stat(tmp_path / "new.csv").st_mode) == 0o640
        kept = tmp_path / "kept.csv"
        kept.write_text("old\n")
        os.chmod(kept, 0o604)
        assert sample(demo_csv, kept, capsys)[0] == 0
        assert stat.S_IMODE(os.stat(kept).st_mode) == 0o604 and kept.read_text() != "old\n"
    finally:
        os.umask(previous)


def test_negative_numbers_in_e_notation_are_values_not_flags(tmp_path, insertion_model, capsys):
    from gdmp_jax.io import save_model

    save_model(tmp_path / "model.npz", insertion_model)
    code = main(["reproduce", str(tmp_path / "model.npz"), "--goal", "0.45", "-3.2e-03", "0.43",
                 "-o", str(tmp_path / "out.csv")])
    _, err = capsys.readouterr()
    assert code == 0, err
    last = np.loadtxt(tmp_path / "out.csv", delimiter=",", skiprows=1)[-1]
    np.testing.assert_allclose(last[1:4], [0.45, -3.2e-3, 0.43], atol=2e-3)  # the rollout's own settling
    code = main(["margin", "--m", "2", "--b", "17", "--t0", "-1E-3"])
    _, err = capsys.readouterr()
    assert code == 2 and "t0" in err and "expected" not in err


def test_a_refused_sweep_or_demo_leaves_no_folder_behind(tmp_path, capsys):
    for args in (["sweep", "--dt", "1e-8", "--out"], ["sweep", "--m", "0.01", "--kh", "4000", "--out"]):
        out = tmp_path / "new" / "sweep"
        assert main([*args, str(out)]) == 2
        assert not (tmp_path / "new").exists()
    existing = tmp_path / "existing"
    existing.mkdir()
    assert main(["sweep", "--dt", "1e-8", "--out", str(existing)]) == 2
    assert existing.is_dir()
    capsys.readouterr()


def _start_sweep(out):
    """A sweep long enough to be interrupted while it computes, and its process."""
    args = [sys.executable, "-m", "gdmp_jax.cli", "sweep", "--m", "0.2", "4", "24", "--b", "1.7", "34", "24",
            "--duration", "30", "--no-cache", "--out", str(out)]
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while not out.exists() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)  # the folder is made once the paths are checked: the handlers are set
    time.sleep(0.5)
    return proc


@pytest.mark.parametrize("signum, code, word", [(signal.SIGINT, 130, "interrupted"), (signal.SIGTERM, 143, "terminated")])
def test_a_signal_ends_a_sweep_with_one_line_and_no_fragment(tmp_path, signum, code, word):
    out = tmp_path / "sweep"
    proc = _start_sweep(out)
    assert proc.poll() is None, proc.communicate()
    proc.send_signal(signum)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == code, err
    lines = [line for line in err.replace("\r", "\n").splitlines() if line.startswith("gdmp:") or "Traceback" in line]
    assert lines == [f"gdmp: {word} ({'Ctrl-C' if signum == signal.SIGINT else 'SIGTERM'}); no partial file was left"]
    assert not out.exists() or os.listdir(out) == []
    assert _left_running(str(out)) == [], "a figure worker outlived the command"


class _Object:
    """Something a weak reference may point at."""


@pytest.mark.parametrize("where", ["gc callback", "weakref callback"])
@pytest.mark.parametrize("signum, raised", [(signal.SIGTERM, "_Terminated"), (signal.SIGINT, "KeyboardInterrupt")])
def test_a_signal_whose_exception_python_ignores_is_sent_again(signum, raised, where):
    """Python ignores an exception raised in a gc callback (JAX runs one at every collection), a
    weakref callback or a ``__del__``: a sweep sent SIGTERM there ran to its end with exit code 0.
    The signal is sent again, and raised where Python runs."""
    from gdmp_jax import cli

    seen = []

    def callback(*args):
        if not seen:
            seen.append(where)
            signal.raise_signal(signum)  # its exception is raised here, inside the callback

    expected = cli._Terminated if raised == "_Terminated" else KeyboardInterrupt
    target = _Object()
    reference = weakref.ref(target, callback)
    with cli._terminate_as_exception():
        try:
            with pytest.raises(expected):
                if where == "gc callback":
                    gc.callbacks.append(callback)
                    gc.collect()
                else:
                    del target  # the weakref's callback runs now
                time.sleep(5)  # outside the callback: raised here, when the signal comes again
        finally:
            if callback in gc.callbacks:
                gc.callbacks.remove(callback)
    assert seen == [where] and reference is not None


def _left_running(marker: str) -> list:
    """Processes whose command line holds ``marker`` (forked workers keep their parent's), after
    a second's grace; empty where ``/proc`` is missing."""
    time.sleep(1.0)
    found = []
    for pid in filter(str.isdigit, os.listdir("/proc") if os.path.isdir("/proc") else []):
        try:
            with open(f"/proc/{pid}/cmdline", "rb") as fh:
                if marker.encode() in fh.read():
                    found.append(int(pid))
        except OSError:
            continue
    return found


def test_sigterm_while_a_file_is_written_leaves_the_old_file_and_no_fragment(tmp_path):
    """SIGTERM arrives halfway through writing the CSV (the writer is made to send it)."""
    target = tmp_path / "samples.csv"
    target.write_text("previous\n")
    script = f"""
import os, signal, numpy as np
import gdmp_jax.cli._common as common
from gdmp_jax.cli import main
from gdmp_jax.demos import make_demo
d = make_demo("insertion")
np.savetxt({str(tmp_path / 'demo.csv')!r}, np.column_stack([d.t, d.y]), delimiter=",")
real = np.savetxt
def half(fh, *a, **k):
    fh.write("t,s,x\\n0,0,0\\n")
    os.kill(os.getpid(), signal.SIGTERM)
    real(fh, *a, **k)
common.np.savetxt = half
raise SystemExit(main(["sample", {str(tmp_path / 'demo.csv')!r}, "--delta", "0.006", "--no-cache", "-o", {str(target)!r}]))
"""
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 143, proc.stderr
    assert proc.stderr.strip().splitlines() == ["gdmp: terminated (SIGTERM); no partial file was left"]
    assert target.read_text() == "previous\n"
    assert sorted(os.listdir(tmp_path)) == ["demo.csv", "samples.csv"]
