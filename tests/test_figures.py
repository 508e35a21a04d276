"""The command line's figure worker (``gdmp_jax.cli._figures``): a forked process in a fresh
interpreter, drawing here in a process whose JAX runtime is up (this one)."""

import json
import os
import signal
import subprocess
import sys
import textwrap
import threading
import time

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from gdmp_jax.cli._figures import Figures, _host

#: Run in a new interpreter, where JAX has not started: the worker is forked there.
_SCRIPT = textwrap.dedent("""
    import json, os, sys
    import numpy as np
    from gdmp_jax.cli._figures import Figures
    out = sys.argv[1]
    grid = {"axes": {"m": [1.0, 2.0], "b": [3.0, 4.0, 5.0]}, "value": np.arange(6.0).reshape(2, 3)}
    report = {}
    with Figures() as figures:
        report["forked"] = figures._process is not None
        figures.draw("plot_maps", grid, "value", os.path.join(out, "a.png"))
        figures.draw("plot_phase_profiles", {"x": (np.arange(3.0), np.arange(3.0))}, os.path.join(out, "b.png"))
        report["files"] = figures.files()
    report["ended"] = figures._process.exitcode
    try:
        with Figures() as figures:
            figures.draw("plot_maps", {"axes": {"b": [1.0], "m": [2.0]}, "value": np.ones((1, 1))}, "value", "c.png")
            figures.files()
    except RuntimeError as exc:
        report["error"] = str(exc)
    report["killed"] = figures._process.exitcode is not None
    print(json.dumps(report))
""")


def test_a_forked_worker_draws_in_order_and_reports_its_errors(tmp_path):
    done = subprocess.run([sys.executable, "-c", _SCRIPT, str(tmp_path)], capture_output=True, text=True, timeout=300, check=False)
    assert done.returncode == 0, done.stderr[-2000:]
    report = json.loads(done.stdout.strip().splitlines()[-1])
    assert report["forked"] and report["ended"] == 0 and report["killed"]
    assert report["files"] == [str(tmp_path / "a.png"), str(tmp_path / "b.png")]
    assert "plot_maps: ValueError: the first two grid axes must be m and b" in report["error"]
    # the same figure drawn here, where JAX has started and no worker is forked: the same bytes
    jax.devices()
    with Figures() as figures:
        assert figures._process is None
        figures.draw("plot_maps", {"axes": {"m": [1.0, 2.0], "b": [3.0, 4.0, 5.0]}, "value": jnp.arange(6.0).reshape(2, 3)},
                     "value", str(tmp_path / "here.png"))
        assert figures.files() == [str(tmp_path / "here.png")]
    assert (tmp_path / "here.png").read_bytes() == (tmp_path / "a.png").read_bytes()


#: A command that dies without leaving the block (SIGKILL, a crash): it prints its first worker's pid.
_KILLED = textwrap.dedent("""
    import os, signal, sys
    import numpy as np
    from gdmp_jax.cli._figures import Figures
    figures = Figures()
    figures.draw("plot_phase_profiles", {"x": (np.arange(3.0), np.arange(3.0))}, os.path.join(sys.argv[1], "a.png"))
    figures.files()  # drawn: the first worker has forked the second
    print(figures._process.pid, flush=True)
    os.kill(os.getpid(), signal.SIGKILL)
""")


def _group(pgid: int) -> list:
    """The live (not zombie) processes of the process group ``pgid``, from ``/proc``."""
    found = []
    for pid in filter(str.isdigit, os.listdir("/proc")):
        try:
            with open(f"/proc/{pid}/stat") as fh:
                fields = fh.read().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if fields[0] != "Z" and int(fields[2]) == pgid:
            found.append(int(pid))
    return found


def _emptied(pgid: int, seconds: float) -> list:
    """:func:`_group` of ``pgid`` once it is empty, or after ``seconds``."""
    deadline = time.monotonic() + seconds
    while _group(pgid) and time.monotonic() < deadline:
        time.sleep(0.1)
    return _group(pgid)


def _overlaps(a, b) -> bool:
    """Whether the boxes ``a`` and ``b`` share an area."""
    from matplotlib.transforms import Bbox

    overlap = Bbox.intersection(a, b)
    return overlap is not None and overlap.width > 0 and overlap.height > 0


@pytest.mark.skipif(not os.path.isdir("/proc"), reason="reads the process table from /proc")
def test_both_workers_end_when_the_command_is_killed(tmp_path):
    log = tmp_path / "log"
    with open(log, "w") as fh:  # a file, not a pipe: a worker left running would hold a pipe open
        done = subprocess.run([sys.executable, "-c", _KILLED, str(tmp_path)], stdout=fh, stderr=subprocess.STDOUT,
                              timeout=300, check=False)
    assert done.returncode == -signal.SIGKILL, log.read_text()[-2000:]
    group = int(log.read_text().split()[0])
    assert _emptied(group, 10) == []  # an idle worker looks every second (_POLL)


def test_an_error_drawing_here_is_raised_as_it_is():
    jax.devices()
    with pytest.raises(ValueError, match="the first two grid axes"), Figures() as figures:
        figures.draw("plot_maps", {"axes": {"b": [1.0], "m": [2.0]}, "value": np.ones((1, 1))}, "value", "never.png")


def test_what_crosses_to_the_worker_is_numpy_in_the_same_order():
    tree = {"z": jnp.ones(2), "a": [jnp.zeros(1), 3.0, "name"], "t": (jnp.ones(()),)}
    host = _host(tree)
    assert list(host) == ["z", "a", "t"]  # jax.tree_util would sort the keys: a legend's order
    assert all(type(x) is np.ndarray for x in (host["z"], host["a"][0], host["t"][0]))
    assert host["a"][1:] == [3.0, "name"]


def test_no_worker_is_forked_beside_another_thread(monkeypatch):
    from jax._src import xla_bridge

    from gdmp_jax.cli import _figures

    monkeypatch.setattr(xla_bridge, "backends_are_initialized", lambda: False)  # as in a fresh `gdmp`
    stop = threading.Event()
    other = threading.Thread(target=stop.wait)
    other.start()
    try:
        assert not _figures._can_fork()
    finally:
        stop.set()
        other.join()


@pytest.mark.parametrize("scale", [1.0, -12345.678, 1e-5, 3e7])
def test_fixed_layout_keeps_every_label_inside_the_figure_and_off_the_other_panels(scale):
    """:func:`gdmp_jax.plots.fixed_layout` (in place of ``tight_layout``) on a 2 x 2 grid like the
    spatial-sampling figure, with tick labels up to eight characters or an offset text ("1e7"):
    every text lies inside the figure, and no panel's texts overlap another panel's."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    from gdmp_jax.plots import fixed_layout, subplots

    fig, axes = subplots(2, 2, figsize=(11, 7))
    x = np.linspace(0.0, 10.0, 50)
    for ax in axes.ravel():
        ax.plot(x, scale * np.sin(x) + scale)
        ax.set(xlabel="t [s]", ylabel="position [m]", title="(a) a title of the length of the figures' titles")
    fixed_layout(fig)
    renderer = FigureCanvasAgg(fig).get_renderer()
    fig.draw(renderer)  # lays out the ticks and the offset texts
    figure = fig.bbox
    boxes = []
    for ax in axes.ravel():
        box = ax.get_tightbbox(renderer)
        assert figure.x0 <= box.x0 and box.x1 <= figure.x1 and figure.y0 <= box.y0 and box.y1 <= figure.y1
        boxes.append(box)
    for i, a in enumerate(boxes):
        for b in boxes[i + 1:]:
            assert not _overlaps(a, b)


@pytest.mark.parametrize("scale", [1.0, -12345.678, 1e-5, 3e7, 0.97])
@pytest.mark.parametrize("stiffnesses", [1, 2])
def test_the_maps_fixed_layout_keeps_every_label_inside_and_apart(scale, stiffnesses, tmp_path):
    """:data:`gdmp_jax.plots.MAP_LAYOUT` (in place of ``tight_layout``) for a row of three maps
    (``gdmp demo``'s) and for six maps in two rows of four, colorbar labels of up to six characters
    or an offset text: every text lies inside the figure, no panel with its colorbar overlaps
    another, and none overlaps the figure's title."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    from gdmp_jax import plots

    figures = []
    real = plots.save_figure
    try:
        plots.save_figure = lambda fig, *args, **kwargs: figures.append(fig) or real(fig, *args, **kwargs)
        m, b = np.linspace(0.2, 4.0, 20), np.linspace(1.7, 340.0, 30)
        rest = np.arange(3)[:, None] + 0.5 * np.arange(stiffnesses)[None, :]
        values = scale * (1.0 + np.sin(m[:, None, None, None] + 0.01 * b[None, :, None, None] + rest))
        grid = {"axes": {"m": m, "b": b, "t0": np.arange(3) * 0.01, "k_h": 300.0 + 200.0 * np.arange(stiffnesses)},
                "value": values}
        plots.plot_maps(grid, "value", tmp_path / "maps.png", overlay={"values": values, "level": scale, "label": "1"})
    finally:
        plots.save_figure = real
    fig = figures[0]
    renderer = FigureCanvasAgg(fig).get_renderer()
    fig.draw(renderer)
    figure = fig.bbox
    panels = [ax for ax in fig.axes if ax.get_label() != "<colorbar>" and ax.axison]
    bars = [ax for ax in fig.axes if ax.get_label() == "<colorbar>"]
    assert len(panels) == len(bars) == 3 * stiffnesses
    assert len({round(panel.get_position().y0, 3) for panel in panels}) == stiffnesses  # one row, or two
    units = [panel.get_tightbbox(renderer).union([panel.get_tightbbox(renderer), bar.get_tightbbox(renderer)])
             for panel, bar in zip(panels, bars)]
    title = fig._suptitle.get_window_extent(renderer)
    for box in units:
        assert figure.x0 <= box.x0 and box.x1 <= figure.x1 and figure.y0 <= box.y0 and box.y1 <= figure.y1
        assert not _overlaps(box, title)
    for i, a in enumerate(units):
        for other in units[i + 1:]:
            assert not _overlaps(a, other)


def test_named_tuples_cross_as_namespaces_of_numpy():
    from gdmp_jax.sampling import SpatialSamples

    samples = SpatialSamples(t=jnp.arange(3.0), s=jnp.zeros(3), y=jnp.ones((3, 2)), count=jnp.asarray(3),
                             overflow=jnp.asarray(False))
    host = _host({"samples": samples, "pair": (jnp.ones(1), 2.0)})
    assert type(host["samples"]).__name__ == "SimpleNamespace" and type(host["pair"]) is tuple
    assert host["samples"].y.shape == (3, 2) and int(host["samples"].count) == 3 and type(host["samples"].t) is np.ndarray


#: The ``gdmp`` command's start: the worker forked before JAX's import, then JAX's arrays and
#: named tuples drawn. Prints whether the worker was the early one, and what it had loaded.
_EARLY = textwrap.dedent("""
    import json, os, sys
    from gdmp_jax.cli import _figures
    assert "jax" not in sys.modules  # the package and the command line's modules import no JAX
    _figures.fork_early()
    early = _figures._EARLY[0][0].pid
    import jax, jax.numpy as jnp
    from gdmp_jax.loop.metrics import LoopRecord
    fields = {name: jnp.linspace(0.0, 1.0, 5) for name in LoopRecord._fields}
    with _figures.Figures() as figures:
        worker = figures._process.pid
        figures.draw("plot_loop_traces", {"a": LoopRecord(**fields)}, os.path.join(sys.argv[1], "a.png"))
        files = figures.files()
        with open(f"/proc/{worker}/maps") as fh:
            maps = fh.read()
    _figures.fork_early()  # JAX has started now: no fork
    print(json.dumps({"early": early == worker, "files": files, "jaxlib": "jaxlib" in maps,
                      "matplotlib": "matplotlib" in maps, "again": len(_figures._EARLY)}))
""")


@pytest.mark.skipif(not os.path.isdir("/proc"), reason="reads the worker's mapped files from /proc")
def test_the_worker_forked_before_jax_draws_without_importing_it(tmp_path):
    done = subprocess.run([sys.executable, "-c", _EARLY, str(tmp_path)], capture_output=True, text=True, timeout=300,
                          check=False)
    assert done.returncode == 0, done.stderr[-2000:]
    report = json.loads(done.stdout.strip().splitlines()[-1])
    assert report["early"] and report["files"] == [str(tmp_path / "a.png")]
    assert report["matplotlib"] and not report["jaxlib"]  # unpickling the records imported no JAX
    assert report["again"] == 0


@pytest.mark.skipif(not os.path.isdir("/proc"), reason="reads the process table from /proc")
def test_an_early_worker_no_command_took_is_ended(tmp_path):
    """``gdmp demo`` with a bad flag: the worker forked at the start is gone when the command ends."""
    log = tmp_path / "log"
    script = ("import sys; from gdmp_jax.cli import _figures; real = _figures.fork_early\n"
              "def fork(): real(); print(_figures._EARLY[0][0].pid, flush=True)\n"
              "_figures.fork_early = fork; sys.argv = ['gdmp', 'demo', '--no-such-flag']\n"
              "from gdmp_jax.cli import console; console()")
    with open(log, "w") as fh:  # a file: a worker left running would hold a pipe open
        done = subprocess.run([sys.executable, "-c", script], stdout=fh, stderr=subprocess.STDOUT, timeout=300, check=False)
    text = log.read_text()
    assert done.returncode == 2 and "gdmp: error: unrecognized arguments: --no-such-flag" in text, text[-2000:]
    assert _group(int(text.split()[0])) == []


def test_drawing_lists_the_subcommands_that_draw_in_the_workers():
    import inspect

    from gdmp_jax import cli

    drawing = [module.__name__.rsplit(".", 1)[1] for module in cli.COMMANDS if "Figures(" in inspect.getsource(module)]
    assert tuple(drawing) == cli.DRAWING


@pytest.mark.skipif(not os.path.isdir("/proc"), reason="reads the process table from /proc")
def test_an_early_worker_ends_when_the_command_dies_during_its_import(tmp_path):
    """The command gone while the early worker still imports matplotlib (SIGTERM before the
    command's handlers, a crash): the worker knows the command's pid from the fork, not from
    ``getppid()`` after its import (which is then 1), and both workers end."""
    log = tmp_path / "log"
    script = ("import os; from gdmp_jax.cli import _figures; _figures.fork_early(); "
              "print(_figures._EARLY[0][0].pid, flush=True); os._exit(0)")
    with open(log, "w") as fh:  # a file: a worker left running would hold a pipe open
        done = subprocess.run([sys.executable, "-c", script], stdout=fh, stderr=subprocess.STDOUT, timeout=300, check=False)
    assert done.returncode == 0, log.read_text()[-2000:]
    group = int(log.read_text().split()[0])
    assert _emptied(group, 15) == []  # the import, then a look every second (_POLL)


def test_a_path_crosses_as_its_curve():
    from gdmp_jax.demos import make_demo
    from gdmp_jax.path import curve
    from gdmp_jax.primitives.gdmp import fit_model

    demo = make_demo("insertion")
    path = fit_model(demo.t, demo.y, 0.02).path
    grid, fitted = _host({"path": path})["path"]
    expected = curve(path)
    np.testing.assert_array_equal(grid, expected[0])
    np.testing.assert_array_equal(fitted, expected[1])


def test_an_early_workers_warnings_are_one_line(tmp_path):
    """A warning while drawing in the worker forked before the command's settings (an all-NaN
    overlay: NumPy's ``nanmin``) is the command line's one line ``gdmp: warning: ...``."""
    script = textwrap.dedent("""
        import os, sys
        import numpy as np
        from gdmp_jax.cli import _figures
        _figures.fork_early()
        grid = {"axes": {"m": [1.0, 2.0], "b": [3.0, 4.0, 5.0]}, "value": np.arange(6.0).reshape(2, 3)}
        with _figures.Figures() as figures:
            figures.draw("plot_maps", grid, "value", os.path.join(sys.argv[1], "a.png"),
                         overlay={"values": np.full((2, 3), np.nan), "level": 0.0, "label": "x"})
            figures.files()
    """)
    done = subprocess.run([sys.executable, "-c", script, str(tmp_path)], capture_output=True, text=True, timeout=300,
                          check=False)
    assert done.returncode == 0, done.stderr[-2000:]
    assert "gdmp: warning: All-NaN slice encountered" in done.stderr
    assert "RuntimeWarning" not in done.stderr
