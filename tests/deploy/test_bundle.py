"""The vehicle bundle: build, verify, load, tampering, safe tarball extraction, the CLI."""

from __future__ import annotations

import copy
import hashlib
import io
import json
import re
import tarfile
import tempfile
from datetime import datetime
from pathlib import Path

import numpy as np
import onnx
import pytest
import torch
from cli_helpers import error_line, twopoint
from onnx import TensorProto, helper
from yolo_helpers import micro_yolo

import twopoint.deploy.bundle as bundle_mod
from twopoint.autorally import TOPIC_CAMERA_INFO
from twopoint.bags import AtomicBagWriter
from twopoint.camera import (
    CameraModel,
    camera_info_message,
    load_extrinsics,
    load_intrinsics,
)
from twopoint.deploy.bundle import (
    FORMAT_VERSION,
    build_bundle,
    load_bundle,
    tarball_path,
    verify_bundle,
)
from twopoint.deploy.config import VehicleConfig
from twopoint.errors import TwopointError
from twopoint.models.common.onnx_export import export_onnx
from twopoint.models.lanecost.module import LaneCostModule

REPO = Path(__file__).resolve().parents[2]
EXTRINSICS = REPO / "configs" / "camera" / "autorally.yaml"
INTRINSICS = """\
image_width: 640
image_height: 512
camera_name: left_camera
camera_matrix: {rows: 3, cols: 3, data: [407.5, 0.0, 319.25, 0.0, 409.0, 255.75, 0.0, 0.0, 1.0]}
distortion_model: plumb_bob
distortion_coefficients: {rows: 1, cols: 5, data: [0.0, 0.0, 0.0, 0.0, 0.0]}
"""


# ----- fixtures ------------------------------------------------------------------------------------
def _identity_onnx(path: Path) -> Path:
    """A real ONNX model: y = Identity(x) on a 1x3x8x8 image."""
    x = helper.make_tensor_value_info("image", TensorProto.FLOAT, [1, 3, 8, 8])
    y = helper.make_tensor_value_info("cost", TensorProto.FLOAT, [1, 3, 8, 8])
    graph = helper.make_graph([helper.make_node("Identity", ["image"], ["cost"])], "lane", [x], [y])
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    onnx.checker.check_model(model)
    onnx.save(model, str(path))
    return path


def _conv_onnx(path: Path) -> Path:
    """A real ONNX model: a 1x1 convolution 3 -> 6 channels with weights."""
    rng = np.random.default_rng(0)
    w = helper.make_tensor(
        "w", TensorProto.FLOAT, [6, 3, 1, 1], rng.normal(size=18).astype(np.float32).tolist()
    )
    x = helper.make_tensor_value_info("image", TensorProto.FLOAT, [1, 3, 8, 8])
    y = helper.make_tensor_value_info("grid", TensorProto.FLOAT, [1, 6, 8, 8])
    node = helper.make_node("Conv", ["image", "w"], ["grid"], kernel_shape=[1, 1])
    graph = helper.make_graph([node], "detector", [x], [y], initializer=[w])
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    onnx.checker.check_model(model)
    onnx.save(model, str(path))
    return path


@pytest.fixture(scope="module")
def inputs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("inputs")
    (d / "left.yaml").write_text(INTRINSICS)
    (d / "not_onnx.onnx").write_text("camera_matrix: not a network\n")
    torch.manual_seed(0)
    lane = LaneCostModule(net={"channels": 4, "depth": 3}).eval()
    det = micro_yolo(d)
    export_onnx(lane, d / "lane.onnx")
    export_onnx(det, d / "yolo.onnx")
    return {
        "lanecost": d / "lane.onnx",
        "detector": d / "yolo.onnx",
        "identity": _identity_onnx(d / "identity.onnx"),
        "conv": _conv_onnx(d / "conv.onnx"),
        "intrinsics": d / "left.yaml",
        "not_onnx": d / "not_onnx.onnx",
    }


@pytest.fixture(scope="module")
def camera(inputs: dict[str, Path]) -> CameraModel:
    return load_intrinsics(inputs["intrinsics"], load_extrinsics(EXTRINSICS))


def _vehicle(K_a: float = 25.0, mode: str = "follow") -> VehicleConfig:
    v = VehicleConfig()
    v.controller.model.K_a = K_a
    v.runtime.mode = mode
    v.runtime.speed_mps = 5.5
    v.runtime.costmap.far_row = 40
    return v


def _build(out: Path, inputs: dict[str, Path], camera: CameraModel, **kw) -> Path:
    vehicle = kw.pop("vehicle", None) or _vehicle()
    return build_bundle(out, inputs["lanecost"], inputs["detector"], vehicle, camera, **kw)


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _rehash(bundle: Path, name: str) -> None:
    """Update manifest.json for an edited ``name`` (so only the schema can refuse it)."""
    m = json.loads((bundle / "manifest.json").read_text())
    m["files"][name] = {"sha256": _sha256(bundle / name), "size": (bundle / name).stat().st_size}
    (bundle / "manifest.json").write_text(json.dumps(m))


def _assert_same_camera(a: CameraModel, b: CameraModel) -> None:
    np.testing.assert_allclose(a.K, b.K, rtol=0, atol=1e-12)
    np.testing.assert_allclose(a.base_T_cam, b.base_T_cam, rtol=0, atol=1e-12)
    np.testing.assert_allclose(a.D, b.D, rtol=0, atol=0)
    assert (a.width, a.height, a.frame_id) == (b.width, b.height, b.frame_id)


# ----- build, verify, load -------------------------------------------------------------------------
def test_build_verify_load_round_trip(tmp_path, inputs, camera) -> None:
    vehicle = _vehicle()
    out = build_bundle(
        tmp_path / "car_v3", inputs["lanecost"], inputs["detector"], vehicle, camera, version="3"
    )
    assert out == tmp_path / "car_v3"
    names = {"manifest.json", "lanecost.onnx", "detector.onnx", "vehicle.yaml", "camera.yaml"}
    assert {p.name for p in out.iterdir()} == names
    assert sorted(p.name for p in tmp_path.iterdir()) == ["car_v3"]  # no partial left

    m = verify_bundle(out)
    assert m.format_version == FORMAT_VERSION == 1
    assert (m.name, m.version) == ("car_v3", "3")
    assert m.twopoint_version == __import__("twopoint").__version__
    assert datetime.fromisoformat(m.created).utcoffset().total_seconds() == 0
    assert m.git_commit == "unknown" or re.fullmatch(r"[0-9a-f]{40}", m.git_commit)
    assert set(m.files) == names - {"manifest.json"}
    for name, entry in m.files.items():
        assert entry.size == (out / name).stat().st_size
        assert entry.sha256 == _sha256(out / name)
    assert m.files["lanecost.onnx"].sha256 == _sha256(inputs["lanecost"])
    raw = json.loads((out / "manifest.json").read_text())
    assert raw["format_version"] == 1 and raw["files"]["detector.onnx"]["size"] > 0

    b = load_bundle(out)
    assert b.root == out and b.manifest == raw
    assert b.vehicle == vehicle and b.vehicle != VehicleConfig()
    assert b.vehicle.controller.model.K_a == 25.0 and b.vehicle.runtime.costmap.far_row == 40
    _assert_same_camera(b.camera, camera)
    assert b.lanecost_onnx.read_bytes() == inputs["lanecost"].read_bytes()
    assert b.detector_onnx is not None
    assert b.detector_onnx.read_bytes() == inputs["detector"].read_bytes()
    # camera.yaml is both a ROS camera_info file and an extrinsics file of the camera module
    _assert_same_camera(
        load_intrinsics(out / "camera.yaml", load_extrinsics(out / "camera.yaml")), camera
    )


def test_bundle_without_detector(tmp_path, inputs, camera) -> None:
    vehicle = _vehicle(mode="lanecost")
    out = build_bundle(tmp_path / "b", inputs["lanecost"], None, vehicle, camera)
    assert "detector.onnx" not in verify_bundle(out).files
    b = load_bundle(out)
    assert b.detector_onnx is None and b.vehicle == vehicle
    with pytest.raises(TwopointError, match="follow needs a detector"):
        build_bundle(tmp_path / "c", inputs["lanecost"], None, _vehicle(mode="follow"), camera)
    assert not (tmp_path / "c").exists()


def test_build_refuses_a_non_rigid_mount(tmp_path, inputs, camera) -> None:
    bad = CameraModel(K=camera.K, width=640, height=512, base_T_cam=np.diag([2.0, 1, 1, 1]))
    with pytest.raises(TwopointError, match="rigid"):
        _build(tmp_path / "b", inputs, bad)


# ----- tampering -----------------------------------------------------------------------------------
def _flip_byte(b: Path) -> str:
    data = bytearray((b / "lanecost.onnx").read_bytes())
    data[len(data) // 2] ^= 0x01
    (b / "lanecost.onnx").write_bytes(bytes(data))
    return "lanecost.onnx: sha256 differs"


def _edit_vehicle(b: Path) -> str:
    text = (b / "vehicle.yaml").read_text()
    assert "K_a: 25.0" in text
    (b / "vehicle.yaml").write_text(text.replace("K_a: 25.0", "K_a: 95.0"))
    return "vehicle.yaml: sha256 differs"


def _grow(b: Path) -> str:
    with open(b / "camera.yaml", "a") as f:
        f.write("\n")
    return "camera.yaml: .* bytes, manifest.json says"


def _delete(b: Path) -> str:
    (b / "camera.yaml").unlink()
    return "camera.yaml: missing"


def _extra(b: Path) -> str:
    (b / "notes.txt").write_text("hello\n")
    return "notes.txt: an extra file"


def _drop_entry(b: Path) -> str:
    m = json.loads((b / "manifest.json").read_text())
    del m["files"]["detector.onnx"]
    (b / "manifest.json").write_text(json.dumps(m))
    return "detector.onnx: an extra file, not listed in manifest.json"


def _drop_required_entry(b: Path) -> str:
    m = json.loads((b / "manifest.json").read_text())
    del m["files"]["vehicle.yaml"]
    (b / "vehicle.yaml").unlink()
    (b / "manifest.json").write_text(json.dumps(m))
    return "manifest.json: does not list vehicle.yaml"


def _future_format(b: Path) -> str:
    m = json.loads((b / "manifest.json").read_text())
    m["format_version"] = 2
    (b / "manifest.json").write_text(json.dumps(m))
    return "manifest.json: unknown bundle format version 2"


def _garbage_manifest(b: Path) -> str:
    (b / "manifest.json").write_text("{not json")
    return "manifest.json: unreadable manifest"


def _no_manifest(b: Path) -> str:
    (b / "manifest.json").unlink()
    return "manifest.json: missing"


def _traversal_entry(b: Path) -> str:
    m = json.loads((b / "manifest.json").read_text())
    m["files"]["../lane.onnx"] = m["files"]["lanecost.onnx"]
    (b / "manifest.json").write_text(json.dumps(m))
    return "manifest.json: unreadable manifest \\(bad file name '../lane.onnx'\\)"


TAMPERING = [
    _flip_byte,
    _edit_vehicle,
    _grow,
    _delete,
    _extra,
    _drop_entry,
    _drop_required_entry,
    _future_format,
    _garbage_manifest,
    _no_manifest,
    _traversal_entry,
]


@pytest.mark.parametrize("tamper", TAMPERING, ids=lambda f: f.__name__.strip("_"))
def test_tampering_is_refused_naming_the_file(tmp_path, inputs, camera, tamper) -> None:
    b = _build(tmp_path / "bundle", inputs, camera)
    verify_bundle(b)  # fine before
    pattern = tamper(b)
    for fn in (verify_bundle, load_bundle):
        with pytest.raises(TwopointError, match=f"^{re.escape(str(b))}/{pattern}") as exc:
            fn(b)
        assert "\n" not in str(exc.value)


_RESIGNED = {
    # edit of the built bundle's vehicle.yaml (re-signed in manifest.json) -> verify's message
    "unknown_key": (("K_a: 25.0", "K_x: 25.0"), r"vehicle.yaml: unknown key controller.model.K_x"),
    "rate_word": (("rate_hz: 40.0", "rate_hz: fast"), r"vehicle.yaml: car.rate_hz: "),
    "rate_negative": (
        ("rate_hz: 40.0", "rate_hz: -40"),
        r"vehicle.yaml: car.rate_hz=-40.0: must be > 0",
    ),
    "speed_zero": (
        ("speed_mps: 5.5", "speed_mps: 0"),
        r"vehicle.yaml: runtime.speed_mps=0.0: must be > 0",
    ),
    "broken_yaml": (("controller:", "controller: [ {"), r"vehicle.yaml: not valid YAML"),
    "rows_swapped": (
        ("far_row: 40", "far_row: 10"),
        r"vehicle.yaml: runtime.costmap.near_row=15: must be < far_row=10",
    ),
}


@pytest.mark.parametrize("case", sorted(_RESIGNED))
def test_verify_refuses_a_resigned_vehicle_yaml_the_runtime_cannot_run(
    tmp_path, inputs, camera, case
) -> None:
    (old, new), message = _RESIGNED[case]
    b = _build(tmp_path / "bundle", inputs, camera)
    text = (b / "vehicle.yaml").read_text()
    assert old in text
    (b / "vehicle.yaml").write_text(text.replace(old, new, 1))
    _rehash(b, "vehicle.yaml")  # the files agree with the manifest: only the contents refuse it
    for fn in (verify_bundle, load_bundle):
        with pytest.raises(TwopointError, match=rf"^{re.escape(str(b))}/{message}") as exc:
            fn(b)
        assert "\n" not in str(exc.value)
    assert verify_bundle(b, contents=False).files  # the manifest alone still agrees


def test_a_bundle_from_the_earlier_trackers_loads_and_names_its_retired_keys(
    tmp_path, inputs, camera, capsys
) -> None:
    """vehicle.yaml of a bundle built before the box-model lead tracker (sigma_u_px, sigma_v_px,
    gate_chi2) and the arc-length lane track (extrapolation_rad): loads with today's defaults for
    both tracks, one stderr line per tracker names its keys."""
    b = _build(tmp_path / "bundle", inputs, camera)
    text = (b / "vehicle.yaml").read_text()
    old, old_lane = "      sigma_px: 3.0\n", "      gate_sigma: 5.0\n"
    assert old in text and text.count(old_lane) == 1
    retired = "      sigma_u_px: 2.5\n      sigma_v_px: 2.5\n      gate_chi2: 13.8\n"
    retired_lane = old_lane + "      extrapolation_rad: 0.3\n"
    (b / "vehicle.yaml").write_text(
        text.replace(old, retired, 1).replace(old_lane, retired_lane, 1)
    )
    _rehash(b, "vehicle.yaml")
    loaded = load_bundle(b)
    assert loaded.vehicle.runtime.features.lead.sigma_px == 3.0
    assert loaded.vehicle.runtime.features.lane.gate_sigma == 5.0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2
    assert "runtime.features.lead.sigma_u_px" in err[0] and "gate_chi2" in err[0]
    assert "runtime.features.lane.extrapolation_rad" in err[1]
    # a key no release wrote is still refused
    (b / "vehicle.yaml").write_text(text.replace(old, "      sigma_w_px: 1.0\n", 1))
    _rehash(b, "vehicle.yaml")
    with pytest.raises(TwopointError, match=r"unknown key runtime.features.lead.sigma_w_px"):
        load_bundle(b)


def test_verify_refuses_swapped_models(tmp_path, inputs, camera) -> None:
    b = _build(tmp_path / "bundle", inputs, camera)
    lane, det = (b / "lanecost.onnx").read_bytes(), (b / "detector.onnx").read_bytes()
    (b / "lanecost.onnx").write_bytes(det)
    (b / "detector.onnx").write_bytes(lane)
    _rehash(b, "lanecost.onnx")
    _rehash(b, "detector.onnx")
    with pytest.raises(TwopointError, match=rf"^{re.escape(str(b))}/lanecost.onnx: a yolov2 ONNX"):
        verify_bundle(b)
    # an ONNX of ours with its kind but no runnable shape: a lane "net" answering 3 channels
    (b / "lanecost.onnx").write_bytes(_tagged(inputs["identity"], tmp_path / "x.onnx").read_bytes())
    (b / "detector.onnx").write_bytes(det)
    _rehash(b, "lanecost.onnx")
    _rehash(b, "detector.onnx")
    with pytest.raises(
        TwopointError, match=r"lanecost.onnx: lane net input 8x8, the runtime needs"
    ):
        verify_bundle(b)


def _tagged(src: Path, dest: Path, name: str = "lanecost") -> Path:
    """``src`` with metadata_props model_name=``name`` (our kind, but not our shapes)."""
    m = onnx.load(str(src))
    onnx.helper.set_model_props(m, {"model_name": name})
    onnx.save(m, str(dest))
    return dest


@pytest.mark.parametrize(
    "slot, model, message",
    [
        ("lanecost", "detector", "a yolov2 ONNX model, not lanecost"),
        ("detector", "lanecost", "a lanecost ONNX model, not yolov2"),
        ("lanecost", "identity", "not a twopoint ONNX export"),
    ],
)
def test_build_refuses_a_model_in_the_wrong_slot(
    tmp_path, inputs, camera, slot, model, message
) -> None:
    paths = {"lanecost": inputs["lanecost"], "detector": inputs["detector"], slot: inputs[model]}
    with pytest.raises(TwopointError, match=rf"^{re.escape(str(inputs[model]))}: {message}"):
        build_bundle(tmp_path / "car", paths["lanecost"], paths["detector"], _vehicle(), camera)
    assert list(tmp_path.iterdir()) == []


def test_loading_a_bundle_refuses_what_replay_cannot_run(tmp_path, inputs, camera) -> None:
    """The negative rate reached replay as Hydra's 4-line InstantiationException (exit 1)."""
    from twopoint.deploy.vehicle import runtime_from_bundle

    b = _build(tmp_path / "bundle", inputs, camera)
    text = (b / "vehicle.yaml").read_text()
    (b / "vehicle.yaml").write_text(text.replace("rate_hz: 40.0", "rate_hz: -40"))
    _rehash(b, "vehicle.yaml")
    with pytest.raises(TwopointError, match=r"vehicle.yaml: car.rate_hz=-40.0: must be > 0"):
        runtime_from_bundle(str(b), "lanecost", 4.0)
    (b / "vehicle.yaml").write_text(text.replace("K_a: 25.0", "K_a: 27.5"))
    _rehash(b, "vehicle.yaml")
    assert load_bundle(b).vehicle.controller.model.K_a == 27.5


def test_tarball_round_trip(tmp_path, inputs, camera) -> None:
    out = _build(tmp_path / "car", inputs, camera, tar=True)
    tar = tarball_path(out)
    assert tar == tmp_path / "car.tar.gz" and tar.is_file()
    with tarfile.open(tar) as tf:
        names = tf.getnames()
        assert all(m.uid == 0 and m.uname == "" for m in tf.getmembers())
    assert names[0] == "car" and names[1:] == sorted(names[1:])
    assert set(names[1:]) == {f"car/{p.name}" for p in out.iterdir()}
    assert all(not n.startswith("/") and ".." not in n for n in names)
    assert verify_bundle(tar).files == verify_bundle(out).files

    dest = tmp_path / "unpacked"
    b = load_bundle(tar, extract_to=dest)
    assert b.root == dest / "car"
    assert b.vehicle == _vehicle()
    _assert_same_camera(b.camera, camera)
    assert b.lanecost_onnx.read_bytes() == inputs["lanecost"].read_bytes()
    with pytest.raises(TwopointError, match="extract_to must be an empty"):
        load_bundle(tar, extract_to=dest)


def _rewrite_tar(src: Path, dest: Path, edit=None, extra: list[tarfile.TarInfo] | None = None):
    """Copy tarball ``src`` to ``dest``, editing members' bytes and appending members."""
    with tarfile.open(src) as tf, tarfile.open(dest, "w:gz") as out:
        for m in tf.getmembers():
            data = tf.extractfile(m).read() if m.isfile() else None
            if data is not None and edit is not None:
                data = edit(m.name, data)
                m = copy.copy(m)
                m.size = len(data)
            out.addfile(m, io.BytesIO(data) if data is not None else None)
        for m in extra or []:
            out.addfile(m, io.BytesIO(b"x" * m.size) if m.isfile() else None)


def test_tampered_tarball_is_refused_naming_the_member(tmp_path, inputs, camera) -> None:
    out = _build(tmp_path / "car", inputs, camera, tar=True)
    bad = tmp_path / "bad.tar.gz"
    flip = {"car/vehicle.yaml": lambda d: d.replace(b"K_a: 25.0", b"K_a: 95.0")}
    _rewrite_tar(tarball_path(out), bad, edit=lambda n, d: flip.get(n, lambda x: x)(d))
    with pytest.raises(TwopointError, match=rf"^{re.escape(str(bad))}:car/vehicle.yaml: sha256"):
        verify_bundle(bad)
    dest = tmp_path / "x"
    with pytest.raises(TwopointError, match="vehicle.yaml"):
        load_bundle(bad, extract_to=dest)
    assert list(dest.iterdir()) == []  # a refused bundle is not left behind
    (tmp_path / "junk.tar.gz").write_bytes(b"\x1f\x8b not really gzip")
    with pytest.raises(TwopointError, match="junk.tar.gz: not a readable .tar.gz"):
        verify_bundle(tmp_path / "junk.tar.gz")


def _member(name: str, kind: bytes = tarfile.REGTYPE, link: str = "", size: int = 0):
    m = tarfile.TarInfo(name)
    m.type, m.linkname, m.size, m.mode = kind, link, size, 0o644
    return m


MALICIOUS = {
    "dotdot": (lambda t: _member("../evil", size=4), r"'\.\./evil' \(a path out of the bundle\)"),
    "dotdot_inside": (
        lambda t: _member("car/../../evil", size=4),
        r"'car/\.\./\.\./evil' \(a path out",
    ),
    "absolute": (lambda t: _member(f"{t}/evil", size=4), r"\(an absolute name\)"),
    "symlink": (
        lambda t: _member("car/passwd", tarfile.SYMTYPE, "/etc/passwd"),
        r"'car/passwd' \(a link to '/etc/passwd'",
    ),
    "hardlink": (
        lambda t: _member("car/evil", tarfile.LNKTYPE, "../../evil"),
        r"'car/evil' \(a link to '\.\./\.\./evil'",
    ),
    "device": (lambda t: _member("car/null", tarfile.CHRTYPE), r"a device, fifo"),
    "duplicate": (lambda t: _member("./car/lanecost.onnx", size=4), r"\(a duplicate name\)"),
}


@pytest.mark.parametrize("case", list(MALICIOUS))
def test_malicious_tarballs_are_refused(tmp_path, inputs, camera, monkeypatch, case) -> None:
    out = _build(tmp_path / "car", inputs, camera, tar=True)
    work = tmp_path / "work"  # the temporary directories of verify_bundle live here
    work.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(work))
    make, why = MALICIOUS[case]
    bad = tmp_path / f"{case}.tar.gz"
    _rewrite_tar(tarball_path(out), bad, extra=[make(work)])
    before = sorted(p for p in tmp_path.rglob("*"))
    with pytest.raises(TwopointError, match=rf"^{re.escape(str(bad))}: unsafe member .*{why}"):
        verify_bundle(bad)
    dest = work / "a" / "b" / "dest"
    with pytest.raises(TwopointError, match="unsafe member"):
        load_bundle(bad, extract_to=dest)
    assert list(dest.iterdir()) == []
    with pytest.raises(TwopointError, match="unsafe member"):
        load_bundle(bad)
    assert list(work.rglob("*")) == [work / "a", work / "a" / "b", dest]  # temporaries removed
    assert sorted(p for p in tmp_path.rglob("*")) == sorted([*before, *work.rglob("*")])
    assert not list(tmp_path.rglob("evil"))


# ----- atomic builds -------------------------------------------------------------------------------
def test_existing_bundle_needs_force_and_survives_a_refusal(tmp_path, inputs, camera) -> None:
    out = _build(tmp_path / "car", inputs, camera, tar=True)
    old = {p.name: p.read_bytes() for p in out.iterdir()}
    old_tar = tarball_path(out).read_bytes()
    with pytest.raises(TwopointError, match=rf"^{re.escape(str(out))}: exists; force=true"):
        _build(out, inputs, camera, vehicle=_vehicle(K_a=40.0))
    assert {p.name: p.read_bytes() for p in out.iterdir()} == old
    (tmp_path / "car2.tar.gz").write_bytes(b"old")
    with pytest.raises(TwopointError, match="car2.tar.gz: exists"):
        _build(tmp_path / "car2", inputs, camera, tar=True)
    assert not (tmp_path / "car2").exists()
    (tmp_path / "car2.tar.gz").unlink()

    _build(out, inputs, camera, vehicle=_vehicle(K_a=40.0), tar=True, force=True)
    assert load_bundle(out).vehicle.controller.model.K_a == 40.0
    assert (
        load_bundle(
            tarball_path(out), extract_to=tmp_path / "unpacked"
        ).vehicle.controller.model.K_a
        == 40.0
    )
    assert tarball_path(out).read_bytes() != old_tar
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no .partial, .old


def test_force_never_replaces_a_directory_that_is_not_a_bundle(tmp_path, inputs, camera) -> None:
    home = tmp_path / "home"
    home.mkdir()
    (home / "thesis.tex").write_text("years of work")
    with pytest.raises(TwopointError, match="not a bundle"):
        _build(home, inputs, camera, force=True)
    assert (home / "thesis.tex").read_text() == "years of work"


def test_failed_build_leaves_no_partial(tmp_path, inputs, camera, monkeypatch) -> None:
    with pytest.raises(TwopointError, match=rf"^{re.escape(str(inputs['not_onnx']))}: not an"):
        build_bundle(tmp_path / "car", inputs["not_onnx"], None, _vehicle("lanecost"), camera)
    assert list(tmp_path.iterdir()) == []
    with pytest.raises(TwopointError, match="missing.onnx: lanecost model not found"):
        build_bundle(tmp_path / "car", tmp_path / "missing.onnx", None, _vehicle(), camera)
    assert list(tmp_path.iterdir()) == []

    # a failure after the partial directory was written: the old bundle stays, nothing else
    out = _build(tmp_path / "car", inputs, camera)
    old = {p.name: p.read_bytes() for p in out.iterdir()}

    def broken_tar(*args, **kwargs):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(bundle_mod, "_write_tar", broken_tar)
    with pytest.raises(OSError, match="No space"):
        _build(out, inputs, camera, vehicle=_vehicle(K_a=40.0), tar=True, force=True)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["car"]
    assert {p.name: p.read_bytes() for p in out.iterdir()} == old


# ----- the CLI -------------------------------------------------------------------------------------
def _camera_bag(path: Path, camera: CameraModel) -> Path:
    with AtomicBagWriter(path) as bag:
        for i in range(3):
            t_ns = 1_600_000_000_000_000_000 + i * 25_000_000
            bag.write(TOPIC_CAMERA_INFO, t_ns, camera_info_message(camera, t_ns))
    return path


def test_cli_build_and_verify(tmp_path, inputs, camera) -> None:
    out = tmp_path / "car"
    res = twopoint(
        None,
        "bundle",
        "build",
        f"lanecost={inputs['lanecost']}",
        f"detector={inputs['detector']}",
        f"camera_info={inputs['intrinsics']}",
        "mode=follow",
        "speed=5.5",
        "vehicle.controller.model.K_a=25",
        f"out={out}",
        "tar=true",
    )
    assert res.returncode == 0, res.stderr
    assert "lanecost.onnx" in res.stdout and str(tarball_path(out)) in res.stdout
    b = load_bundle(out)
    assert b.vehicle.controller.model.K_a == 25.0
    assert b.vehicle.runtime.mode == "follow" and b.vehicle.runtime.speed_mps == 5.5
    assert b.vehicle.car.speed_pid.target_mps == 5.5
    _assert_same_camera(b.camera, camera)

    for path in (out, tarball_path(out)):
        res = twopoint(None, "bundle", "verify", f"path={path}")
        assert res.returncode == 0, res.stderr
        lines = res.stdout.strip().splitlines()
        assert lines[-1] == "OK"
        for name in ("lanecost.onnx", "detector.onnx", "vehicle.yaml", "camera.yaml"):
            assert any(ln.split()[0] == name for ln in lines[1:-1]), res.stdout

    data = bytearray((out / "detector.onnx").read_bytes())
    data[-1] ^= 0xFF
    (out / "detector.onnx").write_bytes(bytes(data))
    res = twopoint(None, "bundle", "verify", f"path={out}")
    line = error_line(res, "bundle verify")
    assert (
        line
        == f"twopoint bundle verify: error: {out}/detector.onnx: sha256 differs from manifest.json (the file was changed)"
    )
    assert "OK" not in res.stdout


def test_cli_refusals_and_bag_intrinsics(tmp_path, inputs, camera) -> None:
    res = twopoint(
        None,
        "bundle",
        "build",
        f"lanecost={inputs['not_onnx']}",
        f"camera_info={inputs['intrinsics']}",
        f"out={tmp_path / 'car'}",
    )
    line = error_line(res, "bundle build")
    assert f"{inputs['not_onnx']}: not an ONNX model" in line
    assert list(tmp_path.iterdir()) == []

    bag = _camera_bag(tmp_path / "run.bag", camera)
    res = twopoint(
        None,
        "bundle",
        "build",
        f"lanecost={inputs['lanecost']}",
        f"bag={bag}",
        f"extrinsics={EXTRINSICS}",
        "vehicle.runtime.threads=2",
        f"out={tmp_path / 'car'}",
    )
    assert res.returncode == 0, res.stderr
    b = load_bundle(tmp_path / "car")
    _assert_same_camera(b.camera, camera)
    assert b.vehicle.runtime.threads == 2 and b.vehicle.runtime.mode == "lanecost"

    res = twopoint(None, "bundle", "verify", f"path={tmp_path / 'nowhere'}")
    assert "nowhere: no such bundle" in error_line(res, "bundle verify")


@pytest.mark.parametrize(
    "args, message",
    [
        (["speed=-1"], "vehicle.runtime.speed_mps=-1.0: must be > 0"),
        (["vehicle.car.rate_hz=-40"], "vehicle.car.rate_hz=-40.0: must be > 0"),
        (["vehicle.runtime.nms_iou=0"], "vehicle.runtime.nms_iou=0.0: must be > 0 and <= 1"),
        (["swap"], "a yolov2 ONNX model, not lanecost"),
    ],
)
def test_cli_build_refuses_what_the_runtime_cannot_run(tmp_path, inputs, args, message) -> None:
    lane, det = inputs["lanecost"], inputs["detector"]
    if args == ["swap"]:
        lane, det, args = det, lane, []
    res = twopoint(
        None,
        "bundle",
        "build",
        f"lanecost={lane}",
        f"detector={det}",
        f"camera_info={inputs['intrinsics']}",
        f"out={tmp_path / 'car'}",
        *args,
    )
    assert message in error_line(res, "bundle build")
    assert list(tmp_path.iterdir()) == []


def test_cli_verify_refuses_a_resigned_bundle_in_one_line(tmp_path, inputs, camera) -> None:
    b = _build(tmp_path / "bundle", inputs, camera)
    text = (b / "vehicle.yaml").read_text()
    (b / "vehicle.yaml").write_text(text.replace("rate_hz: 40.0", "rate_hz: fast"))
    _rehash(b, "vehicle.yaml")
    res = twopoint(None, "bundle", "verify", f"path={b}")
    assert f"{b}/vehicle.yaml: car.rate_hz: " in error_line(res, "bundle verify")
    assert "OK" not in res.stdout


def test_out_naming_a_file_is_refused_without_offering_force(tmp_path, inputs, camera) -> None:
    """It said "exists; force=true replaces it", and then force=true refused."""
    f = tmp_path / "notes.txt"
    f.write_text("mine")
    for force in (False, True):
        with pytest.raises(TwopointError, match="exists and is not a bundle directory") as exc:
            _build(f, inputs, camera, force=force)
        assert "force=true" not in str(exc.value)
    assert f.read_text() == "mine"


# ----- a calibrated car ----------------------------------------------------------------------------
DRAWN_INFO = """\
image_width: 640
image_height: 512
camera_name: left_camera
camera_matrix: {rows: 3, cols: 3, data: [415.0, 0.0, 325.0, 0.0, 403.0, 251.0, 0.0, 0.0, 1.0]}
distortion_model: plumb_bob
distortion_coefficients: {rows: 1, cols: 5, data: [-0.22, 0.04, 0.0, 0.0, 0.0]}
"""
DRAWN_MOUNT = (
    "frame_id: left_camera\ntranslation_m: [0.14, -0.01, 0.2]\nrpy_deg: [0.4, 9.1, -0.6]\n"
)


def test_a_calibrated_car_bundle_warps_its_frames_into_the_nets_camera(tmp_path, inputs) -> None:
    """bundle build with another car's calibration: the nets' nominal camera goes in as
    net_camera.yaml, the runtime warps each frame into it and reads boxes in it; trained_on=self
    keeps today's bundle; vehicle_file= puts the calibrated steering into vehicle.yaml."""
    from twopoint.deploy.vehicle import runtime_from_bundle

    (tmp_path / "info.yaml").write_text(DRAWN_INFO)
    (tmp_path / "mount.yaml").write_text(DRAWN_MOUNT)
    (tmp_path / "veh.yaml").write_text("steering_gain: 1.07\nsteering_offset_rad: -0.011\n")
    common = [
        "bundle",
        "build",
        f"lanecost={inputs['lanecost']}",
        f"detector={inputs['detector']}",
        f"camera_info={tmp_path / 'info.yaml'}",
        f"extrinsics={tmp_path / 'mount.yaml'}",
        "mode=follow",
    ]
    r = twopoint(None, *common, f"out={tmp_path / 'car'}", f"vehicle_file={tmp_path / 'veh.yaml'}")
    assert r.returncode == 0, r.stderr
    b = load_bundle(tmp_path / "car")
    assert b.net_camera is not None
    _assert_same_camera(b.net_camera, CameraModel.autorally(640, 512))
    assert b.camera.D[0] == pytest.approx(-0.22) and b.camera.K[0, 0] == 415.0
    veh = b.vehicle.car.vehicle
    assert (veh.steering_gain, veh.steering_offset_rad) == (1.07, -0.011)
    rt = runtime_from_bundle(str(tmp_path / "car"), "follow", 4.0)
    try:
        src = rt.source
        assert src.rectifier is not None
        _assert_same_camera(src.camera, b.net_camera)
        _assert_same_camera(src.car_camera, b.camera)
        frame = np.full((512, 640, 3), 90, np.uint8)
        frame[300:, :320] = 200  # something for the warp to move
        src.on_frame(1_000_000_000, 1_000_000_000, frame)
        log = src.logs[-1]
        assert np.isfinite(log.rectify_ms) and np.isfinite(log.lane_ms)
    finally:
        rt.close()

    r = twopoint(None, *common, f"out={tmp_path / 'self'}", "trained_on=self")
    assert r.returncode == 0, r.stderr
    assert "net_camera.yaml" not in verify_bundle(tmp_path / "self").files
    assert load_bundle(tmp_path / "self").net_camera is None

    r = twopoint(None, *common, f"out={tmp_path / 'bad'}", f"trained_on={tmp_path / 'nope.yaml'}")
    assert r.returncode == 2 and "nope.yaml" in error_line(r, "bundle build")
    assert not (tmp_path / "bad").exists()
