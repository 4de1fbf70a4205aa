"""The ``uois`` segmenter: UOIS-Net-3D's networks laid out as the authors' checkpoints,
checkpoint loading and its errors, mean shift, the camera-frame point cloud, and the
whole pipeline around oracle networks on rendered scenes (IoU with the ground truth).

No published checkpoint can be downloaded here: loading is tested on checkpoints these
tests write in the authors' format, and the pipeline's non-learned stages around
networks that answer what a perfect DSN/RRN would.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from conftest import run_objm
from objm.errors import ConfigError, DataError
from objm.method.cropping import paste_mask
from objm.registry import create_plugin
from objm_plugins.segmenters.uois import UOISSegmenter, camera_xyz
from objm_plugins.segmenters.uois_cluster import GaussianMeanShift
from objm_plugins.segmenters.uois_networks import CheckpointsMissingError, build_dsn, build_rrn
from objm_robots.perception import annotate


def _save(net, path, *, authors=True):
    state = net.state_dict()
    torch.save({"model": {f"module.{k}": v for k, v in state.items()}} if authors else state, path)
    return path


@pytest.fixture(scope="module")
def tiny_checkpoints(tmp_path_factory):
    """A checkpoint folder as the authors publish it, with feature width 8 (fast)."""
    folder = tmp_path_factory.mktemp("uois_ckpt")
    torch.manual_seed(0)
    _save(build_dsn(8), folder / "DepthSeedingNetwork_3D_TOD_checkpoint.pth")
    _save(build_rrn(8), folder / "RRN_OID_checkpoint.pth")
    return folder


@pytest.fixture(scope="module")
def scene():
    """A rendered 4-object current scene with its object-index ground truth."""
    from objm_robots.panda.env import PandaEnv
    from objm_robots.tasks.rearrange import RearrangeTask

    env = PandaEnv(image_size=(240, 180), shadows=True)
    task = RearrangeTask(n_objects=4, settle_s=0.3)
    ep = task.reset(env, seed=11, index=0)
    truth = task.object_seg(ep.initial.seg)
    env.close()
    return ep.initial, truth


# ---------------------------------------------------------------- networks
def test_networks_have_the_published_checkpoints_layout():
    """Names and shapes of the released models (feature width 64), worked out by hand from
    the architecture: ESP modules split 256 channels as 4 × 51 + 52, 1024 as 4 × 204 + 208."""
    dsn, rrn = build_dsn().state_dict(), build_rrn().state_dict()
    expected_dsn = {
        "encoder.layer1.layer1.conv1.weight": (64, 3, 3, 3),
        "encoder.layer1.layer1.gn1.weight": (64,),
        "encoder.layer3a.conv1.weight": (256, 128, 3, 3),
        "encoder.layer3b.conv1.weight": (51, 256, 3, 3),
        "encoder.layer3b.dilated1.weight": (52, 51, 3, 3),
        "encoder.layer3b.dilated16.weight": (51, 51, 3, 3),
        "encoder.layer4b.gn.weight": (512,),
        "encoder.last_layer.conv1.weight": (1024, 512, 3, 3),
        "decoder.fuse_layer.conv1.weight": (204, 1024, 1, 1),
        "decoder.fuse_layer.dilated1.weight": (208, 204, 3, 3),
        "decoder.layer1.channel_reduction_layer.conv1.weight": (512, 1024, 3, 3),
        "decoder.layer1.conv_gn_relu.conv1.weight": (512, 1024, 3, 3),
        "decoder.layer4.conv_gn_relu.conv1.weight": (64, 128, 3, 3),
        "decoder.last_conv.bias": (64,),
        "fg_module.weight": (3, 64, 1, 1),
        "cd_module.weight": (3, 64, 1, 1),
    }
    for key, shape in expected_dsn.items():
        assert tuple(dsn[key].shape) == shape, key
    assert not any(k.endswith("conv1.bias") for k in dsn)  # convolutions before GroupNorm have no bias
    expected_rrn = {
        "encoder.layer1.layer1.conv1.weight": (64, 4, 3, 3),
        "encoder.layer3.layer2.conv1.weight": (256, 256, 3, 3),
        "decoder.fuse_layer.conv1.weight": (1024, 1024, 1, 1),
        "fg_module.weight": (1, 64, 1, 1),
    }
    for key, shape in expected_rrn.items():
        assert tuple(rrn[key].shape) == shape, key
    assert "cd_module.weight" not in rrn and not any(".layer3a." in k for k in rrn)


def test_networks_output_shapes():
    dsn, rrn = build_dsn(8).eval(), build_rrn(8).eval()
    with torch.no_grad():
        logits, offsets = dsn(torch.zeros(2, 3, 48, 64))
        refined = rrn(torch.zeros(3, 3, 224, 224), torch.zeros(3, 224, 224))
    assert logits.shape == (2, 3, 48, 64) and offsets.shape == (2, 3, 48, 64)
    assert refined.shape == (3, 224, 224)


# ---------------------------------------------------------------- checkpoints
def test_checkpoint_folder_in_the_authors_format_loads(tiny_checkpoints):
    seg = create_plugin("segmenter", "uois", checkpoint_dir=str(tiny_checkpoints), device="cpu")
    want = torch.load(tiny_checkpoints / "RRN_OID_checkpoint.pth", weights_only=True)["model"]
    got = seg.rrn.state_dict()
    assert all(torch.equal(got[k[len("module."):]], v) for k, v in want.items())
    assert seg.final_close_morphology is False  # RRN_OID: trained on real images


def test_bare_and_safetensors_state_dicts_load_and_tod_rrn_closes_masks(tmp_path):
    from safetensors.torch import save_file

    dsn = tmp_path / "dsn.safetensors"
    save_file(build_dsn(8).state_dict(), str(dsn))
    rrn = _save(build_rrn(8), tmp_path / "RRN_TOD_checkpoint.pth", authors=False)
    seg = create_plugin("segmenter", "uois", dsn_weights=str(dsn), rrn_weights=str(rrn), device="cpu")
    assert seg.final_close_morphology is True  # an RRN trained on the synthetic TOD data


@pytest.mark.parametrize("case, message", [
    ("none", "needs the UOIS-Net-3D checkpoints: give segmenter.checkpoint_dir or segmenter.dsn_weights and "
             "segmenter.rrn_weights"),
    ("no_dir", "segmenter.checkpoint_dir: no folder at"),
    ("no_file", "segmenter.dsn_weights: no file at"),
    ("swapped", "segmenter.dsn_weights: .* is not a UOIS Depth Seeding Network checkpoint .*takes 4 channels"),
    ("corrupt", "segmenter.rrn_weights: .* is not a readable checkpoint"),
    ("ggcnn", "segmenter.dsn_weights: .* is not a UOIS Depth Seeding Network checkpoint .*is missing"),
])
def test_bad_checkpoints_are_one_line_errors(tiny_checkpoints, tmp_path, case, message):
    from objm_robots.grasping.ggcnn import build_ggcnn

    good_dsn = str(tiny_checkpoints / "DepthSeedingNetwork_3D_TOD_checkpoint.pth")
    good_rrn = str(tiny_checkpoints / "RRN_OID_checkpoint.pth")
    corrupt = tmp_path / "RRN_OID_checkpoint.pth"
    corrupt.write_bytes(b"<html>quota exceeded</html>")
    kwargs = {
        "none": {},
        "no_dir": {"checkpoint_dir": str(tmp_path / "nowhere")},
        "no_file": {"checkpoint_dir": str(tmp_path)},
        "swapped": {"dsn_weights": good_rrn, "rrn_weights": good_rrn},
        "corrupt": {"dsn_weights": good_dsn, "rrn_weights": str(corrupt)},
        "ggcnn": {"dsn_weights": str(_save(build_ggcnn(), tmp_path / "g.pt", authors=False)), "rrn_weights": good_rrn},
    }[case]
    kind = CheckpointsMissingError if case in ("none", "no_dir", "no_file") else DataError
    with pytest.raises(kind, match=message) as err:
        create_plugin("segmenter", "uois", device="cpu", **kwargs)
    assert "github.com/chrisdxie/uois" in str(err.value) and "\n" not in str(err.value)


def test_bad_options_name_the_key(tiny_checkpoints):
    with pytest.raises(ConfigError, match=r"segmenter.rrn_threshold=1.5 must lie strictly between 0 and 1"):
        create_plugin("segmenter", "uois", checkpoint_dir=str(tiny_checkpoints), rrn_threshold=1.5)
    with pytest.raises(ConfigError, match=r"segmenter.sigma=0 must be a positive number"):
        create_plugin("segmenter", "uois", checkpoint_dir=str(tiny_checkpoints), sigma=0)


# ---------------------------------------------------------------- geometry and clustering
def test_camera_xyz_is_the_camera_frame_with_y_up(scene):
    render, _ = scene
    cam = render.camera
    xyz = camera_xyz(render.depth, cam)
    world = cam.point_cloud(render.depth)
    w2c = cam.world_to_camera
    opencv = world @ w2c[:3, :3].T + w2c[:3, 3]  # x right, y down, z forward
    valid = render.depth < 0.999 * cam.far
    assert np.allclose(xyz[0][valid], opencv[..., 0][valid], atol=1e-5)
    assert np.allclose(xyz[1][valid], -opencv[..., 1][valid], atol=1e-5)
    assert np.allclose(xyz[2][valid], render.depth[valid], atol=1e-5)
    holes = render.depth.copy()
    holes[:5] = np.nan
    assert (camera_xyz(holes, cam)[:, :5] == 0).all()


def test_mean_shift_recovers_separated_blobs_repeatably():
    gen = torch.Generator().manual_seed(1)
    centres = torch.tensor([[0.0, 0.0, 1.0], [0.15, 0.0, 1.0], [0.0, 0.2, 0.9]])
    truth = torch.arange(3).repeat_interleave(torch.tensor([400, 250, 600]))
    votes = centres[truth] + 0.004 * torch.randn(len(truth), 3, generator=gen)
    ms = GaussianMeanShift(seed=3)
    labels, found = ms.fit(votes)
    assert len(found) == 3
    # The partition is the truth's, up to renaming.
    pairs = {(int(a), int(b)) for a, b in zip(labels, truth)}
    assert len(pairs) == 3 and len({a for a, _ in pairs}) == 3
    for a, b in pairs:
        assert torch.linalg.norm(found[a] - centres[b]) < 0.005
    again, _ = GaussianMeanShift(seed=3).fit(votes)
    assert torch.equal(labels, again)
    few, _ = GaussianMeanShift(num_seeds=200).fit(votes[:7])  # fewer votes than seeds
    assert len(few) == 7


# ---------------------------------------------------------------- the pipeline
class OracleDSN(torch.nn.Module):
    """What a perfect DSN answers: the true classes, and offsets to each object's centre."""

    def __init__(self, truth: np.ndarray) -> None:
        super().__init__()
        self.truth = torch.from_numpy(truth.astype(np.int64))
        self.calls = []

    def forward(self, xyz):
        n, _, hp, wp = xyz.shape
        self.calls.append((hp, wp))
        h, w = self.truth.shape
        logits = torch.zeros(n, 3, hp, wp)
        offsets = torch.zeros(n, 3, hp, wp)
        logits[:, 1] = 1.0  # table everywhere ...
        for j in torch.unique(self.truth[self.truth >= 0]):
            m = torch.zeros(hp, wp, dtype=torch.bool)
            m[:h, :w] = self.truth == j
            logits[:, 2][:, m] = 5.0  # ... but on the objects
            centre = xyz[0][:, m].mean(dim=1)
            offsets[0][:, m] = centre[:, None] - xyz[0][:, m]
        return logits, offsets


class IdentityRRN(torch.nn.Module):
    """An RRN that returns the initial mask (optionally grown by ``grow`` pixels)."""

    def __init__(self, grow: int = 0) -> None:
        super().__init__()
        self.grow = grow
        self.shapes = []

    def forward(self, rgb, masks):
        self.shapes.append((tuple(rgb.shape), tuple(masks.shape)))
        m = masks[:, None]
        if self.grow:
            m = torch.nn.functional.max_pool2d(m, 2 * self.grow + 1, stride=1, padding=self.grow)
        return (m[:, 0] * 2 - 1) * 10


@pytest.mark.slow
def test_pipeline_around_perfect_networks_gives_the_true_masks(scene):
    render, truth = scene
    dsn, rrn = OracleDSN(truth), IdentityRRN()
    seg = UOISSegmenter.with_networks(dsn, rrn, min_area=30, open_close_ksize=3)
    result = seg.run(render.rgb, render.depth, render.camera)
    assert dsn.calls == [(192, 240)]  # 180 rows padded to a multiple of 16
    assert rrn.shapes and all(r[1:] == (3, 224, 224) and m[1:] == (224, 224) for r, m in rrn.shapes)
    masks = seg.masks(render.rgb, render.depth, render.camera)
    owner = annotate(masks, truth)
    ids = sorted(int(j) for j in np.unique(truth[truth >= 0]) if (truth == j).sum() >= 30)
    assert sorted(owner) == ids
    for m, j in zip(masks, owner):
        gt = truth == j
        assert (m & gt).sum() / (m | gt).sum() > 0.9
    assert set(np.unique(result.foreground)) <= {1, 2}
    crops = seg.segment(render.rgb, render.depth, render.camera)
    assert [c.key.split("/")[0].split(":")[0] for c in crops] == ["uois"] * len(masks)
    assert all(np.array_equal(paste_mask(c, render.rgb.shape), m) for c, m in zip(crops, masks))  # Crop.box


def test_overlapping_refinements_go_to_the_nearer_object():
    """Two boxes side by side on a table, the left one taller: an RRN that grows each mask
    (by 30 of its 224 pixels, about 5 image pixels) makes them overlap, and the overlap
    belongs to the nearer (taller) box."""

    class Cam:
        K = np.array([[200.0, 0, 48], [0, 200.0, 32], [0, 0, 1]])
        far = 5.0

    depth = np.full((64, 96), 1.0, np.float32)
    truth = np.full((64, 96), -1)
    depth[20:44, 20:46], truth[20:44, 20:46] = 0.85, 0
    depth[20:44, 46:72], truth[20:44, 46:72] = 0.95, 1
    rgb = np.full((64, 96, 3), 128, np.uint8)
    seg = UOISSegmenter.with_networks(OracleDSN(truth), IdentityRRN(grow=30), min_area=20, open_close=False)
    refined = seg.run(rgb, depth, Cam()).refined
    near = refined[30, 20]
    assert near > 0 and refined[30, 48] == near  # the grown near box took the far box's edge
    assert refined[30, 60] not in (0, near)


def test_no_object_pixels_no_masks(scene):
    render, truth = scene
    seg = UOISSegmenter.with_networks(OracleDSN(np.full_like(truth, -1)), IdentityRRN())
    assert seg.masks(render.rgb, render.depth, render.camera) == []


def test_needs_depth_and_camera(scene):
    render, truth = scene
    seg = UOISSegmenter.with_networks(OracleDSN(truth), IdentityRRN())
    with pytest.raises(DataError, match="needs a depth image and its camera"):
        seg.masks(render.rgb)
    with pytest.raises(DataError, match="needs the camera's intrinsics"):
        seg.masks(render.rgb, render.depth, object())


@pytest.mark.slow
def test_loaded_checkpoints_run_end_to_end(tiny_checkpoints, scene):
    render, _ = scene
    seg = create_plugin("segmenter", "uois", checkpoint_dir=str(tiny_checkpoints), device="cpu", min_area=200)
    masks = seg.masks(render.rgb, render.depth, render.camera)
    assert all(m.shape == render.depth.shape and m.dtype == bool and m.sum() >= 200 for m in masks)
    assert len(masks) == len(seg.masks(render.rgb, render.depth, render.camera))  # repeatable


# ---------------------------------------------------------------- the command
@pytest.mark.slow
def test_rearrange_without_checkpoints_is_a_one_line_error(tmp_path):
    res = run_objm("rearrange", "segmenter=uois", f"hydra.run.dir={tmp_path / 'run'}")
    assert res.returncode == 2
    line = res.stderr.strip().splitlines()[-1]
    assert "segmenter uois needs the UOIS-Net-3D checkpoints" in line and "github.com/chrisdxie/uois" in line


def test_config_file_options_are_the_constructors(tiny_checkpoints):
    import yaml

    from conftest import REPO

    data = yaml.safe_load((REPO / "conf" / "segmenter" / "uois.yaml").read_text())
    options = {k: v for k, v in data.items() if not k.startswith("_") and v != "${device}"}
    seg = create_plugin("segmenter", "uois", **{**options, "checkpoint_dir": str(tiny_checkpoints)})
    # The authors' published settings (min_area scaled to the simulated camera).
    assert (seg.min_area, seg.mean_shift.num_seeds, seg.mean_shift.sigma, seg.mean_shift.epsilon,
            seg.mean_shift.subsample_factor, seg.open_close_ksize, seg.rrn_padding) == (250, 200, 0.02, 0.05, 5, 9,
                                                                                       0.25)


@pytest.mark.slow
def test_rearrange_with_checkpoints_runs_to_the_end_and_reports(tiny_checkpoints, tmp_path):
    """Random tiny networks find nothing useful; the episode still ends and says why."""
    import json

    run = tmp_path / "run"
    res = run_objm("rearrange", "segmenter=uois", f"segmenter.checkpoint_dir={tiny_checkpoints}", "episodes=1",
                   "scene.n_objects=2", "robot.image_size=[160,120]", f"hydra.run.dir={run}")
    assert res.returncode == 0, res.stderr[-2000:]
    results = json.loads((run / "results.json").read_text())
    assert results["segmenter"] == "uois"
    assert "what failed" in res.stdout
