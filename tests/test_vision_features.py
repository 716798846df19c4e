"""VGG16 fc6 features (weights loading included) and the corpus PCA."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from collect.errors import EmilFormatError
from collect.layout import VISION_PCA_FILE
from collect.sample import features_file, sample_manifest, video_file
from collect.vision import vgg_features as vf

SIZE = 32  # the smallest input VGG16 takes; keeps the tests fast on CPU


@pytest.fixture(scope="module")
def model():
    return vf.build_fc6_model(seed=0)


@pytest.fixture(scope="module")
def weights_file(tmp_path_factory, model):
    """A saved truncated VGG16 state dict (features.* + classifier.0.*) as a user would save
    it, except that the 4096 x 25088 fc6 weight is a broadcast view of one random row:
    torch.save stores only a tensor's storage, so the file has the real keys and shapes but
    takes 59 MB instead of 470 MB."""
    state = dict(model.state_dict())
    gen = torch.Generator().manual_seed(99)
    w = state["classifier.0.weight"]
    state["classifier.0.weight"] = torch.randn(w.shape[1], generator=gen).expand(w.shape)
    state["features.0.bias"] = torch.randn(64, generator=gen)
    path = tmp_path_factory.mktemp("weights") / "vgg16_fc6.pt"
    torch.save(state, path)
    return path, state


def frames(n: int, seed: int = 0, h: int = 40, w: int = 60) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 256, (n, h, w, 3), dtype=np.uint8)


# --- features --------------------------------------------------------------------------

def test_fc6_features_are_4096_relu_outputs_per_frame(model):
    f = vf.fc6_features(model, frames(5), input_size=SIZE, batch_size=2)
    assert f.shape == (5, vf.FC6_DIM) and f.dtype == np.float32
    assert f.min() >= 0 and (f > 0).mean() > 0.1
    one = vf.fc6_features(model, frames(5)[3:4], input_size=SIZE)
    np.testing.assert_allclose(one[0], f[3], rtol=1e-4, atol=1e-5)  # batching does not matter


def test_random_weights_are_seeded(model):
    state = torch.get_rng_state()
    again = vf.build_fc6_model(seed=0)
    assert torch.equal(state, torch.get_rng_state())  # the global RNG is left alone
    other = vf.build_fc6_model(seed=1)
    x = frames(2, seed=4)
    a = vf.fc6_features(model, x, SIZE)
    np.testing.assert_array_equal(a, vf.fc6_features(again, x, SIZE))
    assert not np.allclose(a, vf.fc6_features(other, x, SIZE))


def test_frames_are_resized_and_imagenet_normalised():
    mean_colour = np.round(vf.IMAGENET_MEAN * 255).astype(np.uint8)
    x = vf.preprocess_frames(np.broadcast_to(mean_colour, (2, 50, 70, 3)).copy(), 48)
    assert x.shape == (2, 3, 48, 48) and x.dtype == np.float32
    assert np.abs(x).max() < 0.01
    with pytest.raises(ValueError, match="too small"):
        vf.preprocess_frames(frames(1), 16)
    with pytest.raises(ValueError, match="uint8"):
        vf.preprocess_frames(frames(1).astype(np.float32), SIZE)


# --- weights ---------------------------------------------------------------------------

def test_state_dict_file_loads_exactly(weights_file):
    path, state = weights_file
    loaded, used = vf.load_fc6_model(str(path))
    assert used.startswith(f"file:{path}:sha256=") and len(used.rsplit("=", 1)[1]) == 16
    got = loaded.state_dict()
    assert set(got) == set(state)
    assert all(torch.equal(got[k], state[k]) for k in state)
    assert vf.fc6_features(loaded, frames(1), SIZE).shape == (1, vf.FC6_DIM)


def test_full_vgg16_state_dicts_are_accepted(model):
    full = dict(model.state_dict())
    full["classifier.3.weight"] = torch.zeros(2, 2)  # fc7 / fc8 entries are ignored
    full["classifier.6.bias"] = torch.zeros(3)
    target = vf.build_fc6_model(seed=5)
    vf.load_state_dict_into(target, full, "test")
    assert torch.equal(target.state_dict()["features.0.weight"], full["features.0.weight"])


def test_mismatched_state_dicts_fail_clearly(tmp_path, model):
    target = vf.build_fc6_model(seed=5)
    partial = {k: v for k, v in model.state_dict().items() if not k.startswith("classifier")}
    with pytest.raises(vf.VisionWeightsError, match=r"missing keys \['classifier.0.weight'"):
        vf.load_state_dict_into(target, partial, "test")
    extra = {**model.state_dict(), "fc.weight": torch.zeros(1)}
    with pytest.raises(vf.VisionWeightsError, match=r"unexpected keys \['fc.weight'\]"):
        vf.load_state_dict_into(target, extra, "test")
    wrong = {**model.state_dict(), "features.0.weight": torch.zeros(64, 1, 3, 3)}
    with pytest.raises(vf.VisionWeightsError, match=r"features.0.weight has shape \(64, 1, 3, 3\)"):
        vf.load_state_dict_into(target, wrong, "test")
    bad = tmp_path / "bad.pt"
    torch.save(torch.zeros(3), bad)
    with pytest.raises(vf.VisionWeightsError, match="expected a state dict"):
        vf.load_fc6_model(str(bad))
    bad.write_bytes(b"garbage")
    with pytest.raises(vf.VisionWeightsError, match="cannot load"):
        vf.load_fc6_model(str(bad))
    with pytest.raises(vf.VisionWeightsError, match="'imagenet', 'random', 'auto'"):
        vf.load_fc6_model(str(tmp_path / "missing.pt"))


def _hashed_copy(src, folder):
    """A copy of ``src`` named as torch.hub expects: <name>-<first 8 hex of its sha256>.pth."""
    import hashlib
    import shutil

    digest = hashlib.sha256(open(src, "rb").read()).hexdigest()[:8]
    folder.mkdir(parents=True, exist_ok=True)
    return shutil.copy(src, folder / f"vgg16-{digest}.pth")


def test_imagenet_weights_download_into_the_hub_cache_hash_checked(tmp_path, monkeypatch):
    monkeypatch.setattr(torch.hub, "_hub_dir", str(tmp_path / "hub"))
    payload = tmp_path / "payload.bin"
    payload.write_bytes(b"not really VGG16 weights" * 100)
    good = _hashed_copy(payload, tmp_path / "server")
    path = vf.download_imagenet_weights(f"file://{good}")
    assert path == tmp_path / "hub" / "checkpoints" / good.name
    assert path.read_bytes() == payload.read_bytes()
    # a file whose content does not match the hash in its name is refused and not kept
    (tmp_path / "server" / "vgg16-00000000.pth").write_bytes(b"tampered")
    with pytest.raises(vf.VisionWeightsError, match="cannot download.*put torchvision's vgg16-00000000.pth at"):
        vf.download_imagenet_weights(f"file://{tmp_path / 'server' / 'vgg16-00000000.pth'}")
    assert sorted(p.name for p in path.parent.iterdir()) == [good.name]
    # offline: one clear error naming the file and where to put it
    with pytest.raises(vf.VisionWeightsError, match=r"vgg16-397923af.pth at .*hub/checkpoints"):
        vf.download_imagenet_weights("http://127.0.0.1:9/models/vgg16-397923af.pth")


def test_imagenet_weights_load_from_the_cache_or_a_download_and_auto_never_downloads(
        tmp_path, monkeypatch, weights_file):
    monkeypatch.setattr(torch.hub, "_hub_dir", str(tmp_path / "hub"))
    served = _hashed_copy(weights_file[0], tmp_path / "server")
    monkeypatch.setattr(vf, "imagenet_weights_url", lambda: f"file://{served}")
    cache = vf.imagenet_cache_path()
    assert cache == tmp_path / "hub" / "checkpoints" / served.name
    with pytest.warns(UserWarning, match="random weights.*--vgg-weights imagenet"):
        _, used = vf.load_fc6_model("auto", seed=4)
    assert used == "random:seed=4"
    assert not cache.exists()  # auto downloads nothing
    loaded, used = vf.load_fc6_model("imagenet")  # downloads, then loads
    assert used == "imagenet:IMAGENET1K_V1" and cache.is_file()
    assert torch.equal(loaded.state_dict()["features.0.bias"], weights_file[1]["features.0.bias"])
    _, used = vf.load_fc6_model("auto")  # now cached
    assert used == "imagenet:IMAGENET1K_V1"
    monkeypatch.setattr(vf, "imagenet_weights_url", lambda: "http://127.0.0.1:9/vgg16-397923af.pth")
    with pytest.raises(vf.VisionWeightsError, match="cannot download"):
        vf.load_fc6_model("imagenet")


def _state_bits(model) -> dict:
    return {k: (v.dtype, tuple(v.shape), v.contiguous().view(-1).view(torch.uint8).numpy().tobytes())
            for k, v in model.state_dict().items()}


def test_fc6_model_is_laid_out_and_drawn_as_from_torchvisions_vgg16(model):
    """The model is built without torchvision; its modules and its seeded weights are those of
    the torchvision-built model that the corpora were recorded with."""
    from torchvision.models import vgg16

    nn = torch.nn
    with torch.device("meta"):
        tv = vgg16(weights=None, init_weights=False)
    assert repr(model.features) == repr(tv.features) and repr(model.avgpool) == repr(tv.avgpool)
    assert repr(model.classifier[0]) == repr(tv.classifier[0])
    ref = vf._fc6_module_class()().to_empty(device="cpu")  # the old draw, on torchvision's modules
    ref.features, ref.avgpool = tv.features.to_empty(device="cpu"), tv.avgpool
    ref.classifier[0] = tv.classifier[0].to_empty(device="cpu")
    gen = torch.Generator().manual_seed(0)
    with torch.no_grad():
        for m in ref.modules():
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu", generator=gen)
                nn.init.zeros_(m.bias)
            elif isinstance(m, nn.Linear):
                nn.init.normal_(m.weight, 0.0, 0.01, generator=gen)
                nn.init.zeros_(m.bias)
    assert _state_bits(model) == _state_bits(ref)


def test_bf16_random_weights_are_the_rounded_fp32_ones(model):
    drawn = vf.build_fc6_model(seed=0, dtype=torch.bfloat16)  # fc6 drawn in blocks of rows
    assert drawn.classifier[0].weight.dtype == torch.bfloat16
    rounded = vf.with_precision(vf.build_fc6_model(seed=0), "bf16")  # not the shared fp32 fixture:
    # nn.Module.to converts in place, and the later fp32 tests would get a bf16 model
    assert _state_bits(vf.with_precision(drawn, "bf16")) == _state_bits(rounded)
    assert _state_bits(vf.load_fc6_model("random", 0, "bf16")[0]) == _state_bits(rounded)
    assert next(model.parameters()).dtype == torch.float32


NATIVE_BF16 = pytest.mark.skipif(not vf.cpu_supports_bf16(), reason="oneDNN's bf16 convolutions "
                                 "need AVX512-BF16 or AMX (this CPU computes bfloat16 in software only)")


@pytest.mark.parametrize("precision", ["fp32", pytest.param("bf16", marks=NATIVE_BF16)])
def test_fused_forward_gives_the_models_own_bits(model, precision):
    from collect.vision import vgg_fused

    if not vgg_fused.available():
        pytest.skip("this torch has no oneDNN fused operators")
    net = model if precision == "fp32" else vf.with_precision(vf.build_fc6_model(seed=0), "bf16")
    dtype = next(net.parameters()).dtype
    forward = vgg_fused.fused_forward(net, SIZE, 4)
    assert forward is not None and vgg_fused.fused_forward(net, SIZE, 4) is forward  # built once
    x = torch.from_numpy(vf.preprocess_frames(frames(7, seed=3), SIZE)).to(dtype)
    with torch.inference_mode():
        for batch in (x[:4], x[4:]):  # a full and a shorter last batch
            batch = batch.contiguous(memory_format=torch.channels_last)
            want, got = net(batch), forward(batch)
            assert got.dtype == want.dtype and got.shape == want.shape
            assert torch.equal(got.float().view(torch.int32), want.float().view(torch.int32))
    fused = vf.fc6_features(net, frames(7, seed=3), SIZE, batch_size=4)
    with torch.inference_mode():
        eager = np.concatenate([net(x[i:i + 4].contiguous(memory_format=torch.channels_last)).float().numpy()
                                for i in (0, 4)])
    assert fused.tobytes() == eager.tobytes()


@NATIVE_BF16
def test_bf16_features_stay_close_to_fp32(model):
    x = frames(6, seed=2)
    fp32 = vf.fc6_features(model, x, SIZE)
    bf16 = vf.fc6_features(vf.with_precision(vf.build_fc6_model(seed=0), "bf16"), x, SIZE)
    assert bf16.dtype == np.float32
    assert np.linalg.norm(bf16 - fp32) / np.linalg.norm(fp32) < 0.03
    assert vf.resolve_vgg_precision("auto") in vf.PRECISIONS
    with pytest.raises(vf.VisionWeightsError, match="precision 'fp8'"):
        vf.resolve_vgg_precision("fp8")


def test_random_weights_description():
    _, used = vf.load_fc6_model("random", seed=2)
    assert used == "random:seed=2"


# --- PCA -------------------------------------------------------------------------------

def low_rank_data(n=300, d=40, seed=0):
    rng = np.random.default_rng(seed)
    basis = np.linalg.qr(rng.normal(size=(d, 3)))[0].T  # 3 orthonormal directions
    raw = rng.normal(size=(n, 3))
    white = np.linalg.qr(raw - raw.mean(0))[0] * np.sqrt(n - 1)  # exactly uncorrelated, var 1
    scores = white * [10.0, 5.0, 2.0]
    return 7.0 + scores @ basis + rng.normal(0, 0.01, (n, d)), basis


def test_pca_recovers_the_main_directions_in_order():
    x, basis = low_rank_data()
    pca = vf.fit_pca(x, 3)
    assert pca.components.shape == (3, 40)
    np.testing.assert_allclose(np.abs(np.sum(pca.components * basis, axis=1)), 1.0, atol=1e-4)
    assert list(pca.explained_variance) == sorted(pca.explained_variance, reverse=True)
    np.testing.assert_allclose(pca.mean, x.mean(0))
    z = pca.transform(x)
    assert z.shape == (300, 3) and z.dtype == np.float32
    np.testing.assert_allclose(z.var(0, ddof=1), pca.explained_variance, rtol=1e-4)


def test_pca_sign_convention_makes_the_largest_coefficient_positive():
    x, _ = low_rank_data(seed=3)
    for comps in (vf.fit_pca(x, 3).components, vf.fit_pca(-x, 3).components):
        rows = np.arange(3)
        assert (comps[rows, np.abs(comps).argmax(1)] > 0).all()
    np.testing.assert_allclose(vf.fit_pca(x, 3).components, vf.fit_pca(-x, 3).components, atol=1e-8)


@pytest.mark.parametrize("d", [40, 520])  # dense eigh and Lanczos paths
def test_streaming_pca_matches_in_memory_pca(d):
    x, _ = low_rank_data(n=80, d=d, seed=1)
    acc = vf.PCAAccumulator(d)
    for chunk in np.array_split(x, 7):
        acc.update(chunk)
    a, b = acc.fit(3), vf.fit_pca(x, 3)
    assert acc.n == 80
    np.testing.assert_allclose(a.mean, b.mean, atol=1e-9)
    np.testing.assert_allclose(a.components, b.components, atol=1e-6)
    np.testing.assert_allclose(a.explained_variance, b.explained_variance, rtol=1e-6)


def test_streaming_covariance_is_bit_for_bit_the_textbook_formula():
    """The accumulator's in-place update and covariance are the plain formulas' numbers:
    per batch a fresh dsyrk added to the Gram, cov = (triu(G) + triu(G, 1).T - n m m^T) / (n - 1),
    symmetrised."""
    from scipy.linalg.blas import dsyrk

    d = 40
    x, _ = low_rank_data(n=90, d=d, seed=2)
    acc = vf.PCAAccumulator(d)
    gram = np.zeros((d, d), order="F")
    shift = x[0].copy()
    for chunk in np.array_split(x, 6):
        acc.update(chunk)
        gram += dsyrk(1.0, chunk - shift, trans=1)
    assert acc._gram.tobytes(order="A") == gram.tobytes(order="A")
    mean_c = acc._sum / acc.n
    g = np.triu(gram) + np.triu(gram, 1).T
    cov = (g - acc.n * np.outer(mean_c, mean_c)) / (acc.n - 1)
    cov = (cov + cov.T) / 2
    got = acc._covariance(mean_c, block=7)
    assert got.flags["C_CONTIGUOUS"] and got.tobytes() == cov.tobytes()
    acc.update(x[:5])  # the buffer handed to the covariance is not reused
    gram += dsyrk(1.0, x[:5] - shift, trans=1)
    assert acc._gram.tobytes(order="A") == gram.tobytes(order="A")


def test_pca_rejects_impossible_requests():
    with pytest.raises(ValueError, match="19 PCA components to 5 rows"):
        vf.fit_pca(np.zeros((5, 30)), 19)
    with pytest.raises(ValueError, match="dimension"):
        vf.fit_pca(np.ones((30, 5)), 3).transform(np.zeros((2, 4)))


def test_pca_is_saved_with_the_corpus_and_loads_back(tmp_path):
    x, _ = low_rank_data()
    pca = vf.fit_pca(x, 3)
    path = vf.save_pca(tmp_path / VISION_PCA_FILE, pca, "random:seed=0", 64)
    stored = vf.load_pca(path)
    assert (stored.weights, stored.input_size, stored.pca.n_samples) == ("random:seed=0", 64, 300)
    np.testing.assert_array_equal(stored.pca.transform(x[:5]), pca.transform(x[:5]))
    with pytest.raises(EmilFormatError, match="vision PCA"):
        vf.load_pca(tmp_path / "none.npz")


# --- corpus ----------------------------------------------------------------------------

def write_tiny_sample(corpus, number: int, n: int, seed: int):
    from fakes import write_fake_sample

    return write_fake_sample(corpus, number, "push", "red car", n=n, w=48, h=32, seed=seed)


def test_corpus_vision_step_fits_pca_and_extends_every_sample(tmp_path, model):
    from collect.layout import fc6_cache_path
    from collect.plan.vision_step import vision_step
    from collect.vision.views import VisionSettings

    dirs = [write_tiny_sample(tmp_path, i, 12, i) for i in range(2)]
    vision = VisionSettings("random:seed=0", "full", SIZE, "fp32")
    vision_step(tmp_path, lambda: model, vision)
    stored = vf.load_pca(tmp_path / VISION_PCA_FILE)
    assert stored.pca.components.shape == (vf.VI_DIM, vf.FC6_DIM)
    assert (stored.weights, stored.input_size) == ("random:seed=0", SIZE)
    for d in dirs:
        feats = features_file.read_features(d)
        assert feats["vi"].shape == (12, vf.VI_DIM)
        assert sample_manifest.read_manifest(d)["files"] == sample_manifest.file_checksums(d)  # manifest refreshed
        fc6 = vf.fc6_features(model, video_file.read_video(d / "right_cam_vision_full.mp4"), SIZE)
        cached = np.load(fc6_cache_path(tmp_path, vision, "push", int(d.name)))
        np.testing.assert_allclose(cached, fc6.astype(np.float16), rtol=1e-3, atol=1e-3)
        np.testing.assert_allclose(feats["vi"], stored.pca.transform(cached), atol=1e-4)
    both = np.concatenate([features_file.read_features(d)["vi"] for d in dirs])
    np.testing.assert_allclose(both.mean(0), 0, atol=1e-3)  # fitted on exactly these frames
