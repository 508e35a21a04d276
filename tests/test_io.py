import numpy as np
import pytest
from scipy.io import savemat

from gdmp_jax.io import load_demo, load_model, save_model
from gdmp_jax.primitives.gdmp import fit_model


def test_csv_with_and_without_header_npy_and_mat(tmp_path, insertion_demo):
    table = np.column_stack([insertion_demo.t, insertion_demo.y])
    np.savetxt(tmp_path / "h.csv", table, delimiter=",", header="t,x,y,z", comments="")
    np.savetxt(tmp_path / "n.csv", table, delimiter=",")
    np.save(tmp_path / "d.npy", table)
    savemat(tmp_path / "d.mat", {"t": insertion_demo.t, "y": insertion_demo.y})
    savemat(tmp_path / "m.mat", {"demo": table})
    for name in ["h.csv", "n.csv", "d.npy", "d.mat", "m.mat"]:
        t, y = load_demo(tmp_path / name)
        np.testing.assert_allclose(t, insertion_demo.t, atol=1e-12)
        np.testing.assert_allclose(y, insertion_demo.y, atol=1e-12)


def test_quaternion_columns(tmp_path):
    t = np.linspace(0, 1, 101)
    table = np.column_stack([t, t, 0 * t, 0 * t, np.ones_like(t), 0 * t, 0 * t, 0 * t])
    np.save(tmp_path / "q.npy", table)
    _, y = load_demo(tmp_path / "q.npy")
    assert y.shape == (101, 7)
    assert fit_model(t, y, 0.01).samples.y.shape[-1] == 7


@pytest.mark.parametrize(
    "content, match",
    [("t,x,y,z\n0,1,2\n", "4 or 8 columns"), ("0,1,2,3,4\n1,2,3,4,5\n", "4 or 8 columns"), ("a,b\nc,d\n", "line 2, column 1")],
)
def test_malformed_files(tmp_path, content, match):
    f = tmp_path / "bad.csv"
    f.write_text(content)
    with pytest.raises(ValueError, match=match):
        load_demo(f)


def test_missing_and_unknown_files(tmp_path):
    with pytest.raises(ValueError, match="no such file"):
        load_demo(tmp_path / "none.csv")
    (tmp_path / "x.txt").write_text("1")
    with pytest.raises(ValueError, match="unknown extension"):
        load_demo(tmp_path / "x.txt")
    (tmp_path / "m.npz").write_text("not a zip")
    with pytest.raises(ValueError, match="cannot read"):
        load_model(tmp_path / "m.npz")


def test_model_round_trip_bit_for_bit(tmp_path, insertion_model):
    save_model(tmp_path / "m.npz", insertion_model)
    loaded = load_model(tmp_path / "m.npz")
    import jax

    for a, b in zip(jax.tree.leaves(insertion_model), jax.tree.leaves(loaded)):
        a, b = np.asarray(a), np.asarray(b)
        assert a.dtype == b.dtype and a.shape == b.shape
        assert a.tobytes() == b.tobytes()


def test_model_with_joint_path_round_trip(tmp_path, insertion_model, insertion_joint_path):
    import jax

    model = insertion_model._replace(joints=insertion_joint_path)
    save_model(tmp_path / "m.npz", model)
    loaded = load_model(tmp_path / "m.npz")
    assert loaded.joints is not None and load_model_without_joints(tmp_path, insertion_model).joints is None
    for a, b in zip(jax.tree.leaves(model.joints), jax.tree.leaves(loaded.joints)):
        assert np.asarray(a).tobytes() == np.asarray(b).tobytes()


def load_model_without_joints(tmp_path, model):
    save_model(tmp_path / "plain.npz", model)
    return load_model(tmp_path / "plain.npz")


def test_a_failed_write_leaves_the_old_file_byte_for_byte(tmp_path, monkeypatch, insertion_model):
    """Every output goes through a temporary file moved into place: a write that fails midway
    (here numpy's writer raises after a partial write) keeps the previous file and leaves no
    fragment beside it."""
    from gdmp_jax import cli
    from gdmp_jax.io import save_model

    target = tmp_path / "out.csv"
    target.write_text("previous contents\n")
    model_file = tmp_path / "model.npz"
    save_model(model_file, insertion_model)
    before = model_file.read_bytes()

    def broken_savetxt(fh, *args, **kwargs):
        fh.write("partial")
        raise OSError("No space left on device")

    def broken_savez(fh, **arrays):
        fh.write(b"PK partial")
        raise OSError("No space left on device")

    monkeypatch.setattr(np, "savetxt", broken_savetxt)
    monkeypatch.setattr(np, "savez", broken_savez)
    with pytest.raises(OSError):
        cli._write_csv(target, ["t"], [np.arange(3.0)])
    with pytest.raises(OSError):
        save_model(model_file, insertion_model)
    assert target.read_text() == "previous contents\n"
    assert model_file.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["model.npz", "out.csv"]
