"""Visual features as in the paper: VGG16's first dense layer (fc6) per right-eye frame,
reduced to 19 dimensions by a PCA fitted on the whole corpus.

fc6 here is the 4096-unit output of the first fully connected layer *after its ReLU*:
the paper takes "the output of the first dense layer after the convolution and pooling
layers", and in the Keras VGG16 the paper's group used, that layer ('fc1') carries its
ReLU. Frames (the view of ``vision_views``) are resized (cv2 INTER_AREA when shrinking,
INTER_LINEAR when enlarging) to input_size x input_size
(64 by default, the corpus default) and normalised with the ImageNet mean and std. VGG's adaptive average
pool makes any input_size >= 32 work; smaller inputs are much cheaper on CPU
(about 240 ms per frame at 224, 40 ms at 112, 18 ms at 64) but move the features away
from what the ImageNet weights were trained on.

Weights (`load_fc6_model`): 'imagenet' loads torchvision's IMAGENET1K_V1 file from the
torch hub cache (``$TORCH_HOME/hub/checkpoints``) and, where it is not cached, downloads it
through torchvision's weights URL with torch.hub's hash check (`download_imagenet_weights`;
offline that is one clear error naming the file and where to put it); a file path loads a
saved state dict (the full VGG16 one or just the `features.*` + `classifier.0.*` entries
this module needs); 'random' draws weights as torchvision initialises VGG16, from a seeded
generator; 'auto' is 'imagenet' when cached, else 'random' with a warning (it never
downloads). The returned description goes into manifests.

Precision (`PRECISIONS`): 'fp32', or 'bf16' (the model's weights and the input in bfloat16,
channels-last; about 3x faster than fp32 on a CPU with AMX or AVX512-BF16, fc6 within about
0.7 % relative error of fp32); 'auto' is 'bf16' where the CPU has those instructions.

PCA (`fit_pca` in memory by SVD, `PCAAccumulator` streaming by covariance): components
are ordered by explained variance and signed so that each component's largest-magnitude
coefficient is positive. The corpus's PCA is stored in `<corpus>/vision_pca.npz`
(mean, components, ...) so that samples added later are projected with the same basis.
"""
from __future__ import annotations

import warnings
from dataclasses import dataclass
from pathlib import Path
from urllib.parse import urlparse

import cv2
import numpy as np
from scipy.linalg.blas import dsyrk
from scipy.sparse.linalg import eigsh

from collect.errors import EmilFormatError
from collect.sample.features_file import write_npz
from collect.sample.sample_manifest import sha256_file
from collect.vision.vgg_fused import fused_forward

FC6_DIM = 4096
VI_DIM = 19
DEFAULT_INPUT_SIZE = 64  # the corpus default (collect.plan.corpus_plan.DEFAULT_VGG_SIZE)
DEFAULT_BATCH = 32
PRECISIONS = ("fp32", "bf16")
MIN_INPUT_SIZE = 32
_DENSE_EIGH_MAX_DIM = 512
IMAGENET_MEAN = np.array([0.485, 0.456, 0.406], dtype=np.float32)
IMAGENET_STD = np.array([0.229, 0.224, 0.225], dtype=np.float32)
# Keys of a full torchvision VGG16 state dict that the fc6 model does not use.
_UNUSED_PREFIXES = ("classifier.3.", "classifier.6.")


class VisionWeightsError(ValueError):
    """The requested VGG16 weights cannot be used (missing cache file, bad state dict)."""


# --------------------------------------------------------------------------------------
# Model
# --------------------------------------------------------------------------------------

def _torch():
    import torch  # on demand: seconds to import, needed only where fc6 is computed

    return torch


# torchvision's VGG16 configuration "D": output channels of each 3x3 convolution, "M" a pool
VGG16_LAYERS = (64, 64, "M", 128, 128, "M", 256, 256, 256, "M", 512, 512, 512, "M", 512, 512, 512, "M")
_FC6_IN = 512 * 7 * 7
_FC6_INIT_ROWS = 256  # fc6 weight rows drawn at a time (a multiple of 16 elements: see build_fc6_model)


def _fc6_module_class():
    torch = _torch()
    nn = torch.nn

    class VGG16FC6(nn.Module):
        """VGG16 conv/pool stack, adaptive avgpool, first dense layer and its ReLU, laid out
        as torchvision's ``vgg16`` builds them (``make_layers`` of configuration D): the
        same modules in the same order, parameter names `features.*`, `classifier.0.*`
        (built here so that a worker does not import torchvision, ~1.5-2.5 s)."""

        def __init__(self):
            super().__init__()
            layers: list[nn.Module] = []
            channels = 3
            for v in VGG16_LAYERS:
                if v == "M":
                    layers.append(nn.MaxPool2d(kernel_size=2, stride=2))
                else:
                    layers += [nn.Conv2d(channels, v, kernel_size=3, padding=1), nn.ReLU(inplace=True)]
                    channels = v
            self.features = nn.Sequential(*layers)
            self.avgpool = nn.AdaptiveAvgPool2d((7, 7))
            self.classifier = nn.Sequential(nn.Linear(_FC6_IN, 4096), nn.ReLU(inplace=True))

        def forward(self, x):
            x = self.avgpool(self.features(x))
            return self.classifier(torch.flatten(x, 1))

    return VGG16FC6


def _fc6_skeleton():
    """The fc6 model with uninitialised weights (built on the meta device: no init cost)."""
    torch = _torch()

    with torch.device("meta"):
        model = _fc6_module_class()()
    return model.to_empty(device="cpu").eval()


def build_fc6_model(seed: int = 0, dtype=None):
    """VGG16 up to fc6 with random weights drawn as torchvision initialises VGG (conv:
    Kaiming normal, fan-out; linear: N(0, 0.01); biases 0) from a generator seeded with
    `seed` (eval mode; the global torch RNG is not touched).

    ``dtype`` torch.bfloat16: the fc6 weight held in bfloat16, drawn in float32 blocks of
    rows and rounded block by block: torch's CPU normal_ fills a float32 tensor of >= 16
    elements with one uniform per element in order (and transforms them 16 at a time), so
    blocks of a multiple of 16 elements draw the same numbers as the whole, and rounding is
    per element. The same weights as ``with_precision(build_fc6_model(seed), 'bf16')``,
    without the 411 MB float32 copy (its pages cost seconds in a fresh worker)."""
    torch = _torch()
    nn = torch.nn
    model = _fc6_skeleton()
    gen = torch.Generator().manual_seed(int(seed))
    with torch.no_grad():
        for module in model.modules():
            if isinstance(module, nn.Conv2d):
                nn.init.kaiming_normal_(module.weight, mode="fan_out", nonlinearity="relu",
                                        generator=gen)
                nn.init.zeros_(module.bias)
            elif isinstance(module, nn.Linear):
                if dtype is None or dtype == torch.float32:
                    nn.init.normal_(module.weight, 0.0, 0.01, generator=gen)
                else:
                    module.weight = nn.Parameter(_normal_rows(module.weight.shape, dtype, gen))
                nn.init.zeros_(module.bias)
    return model


def _normal_rows(shape, dtype, gen):
    """N(0, 0.01) float32 draws of ``shape`` from ``gen`` (as one normal_ call would draw
    them) rounded to ``dtype``, drawn _FC6_INIT_ROWS rows at a time."""
    torch = _torch()
    rows, cols = int(shape[0]), int(shape[1])
    if (_FC6_INIT_ROWS * cols) % 16:
        raise ValueError(f"blocks of {_FC6_INIT_ROWS} x {cols} are not a multiple of 16 elements")
    out = torch.empty(rows, cols, dtype=dtype)
    block = torch.empty(min(_FC6_INIT_ROWS, rows), cols)
    for i in range(0, rows, _FC6_INIT_ROWS):
        part = block[:min(_FC6_INIT_ROWS, rows - i)]
        torch.nn.init.normal_(part, 0.0, 0.01, generator=gen)
        out[i:i + len(part)].copy_(part)
    return out


def imagenet_cache_path() -> Path:
    """Where torchvision keeps the ImageNet VGG16 weights (torch.hub.get_dir()/checkpoints)."""
    torch = _torch()
    name = Path(urlparse(imagenet_weights_url()).path).name
    return Path(torch.hub.get_dir()) / "checkpoints" / name


def load_state_dict_into(model, state: dict, source: str) -> None:
    """Load a full or truncated VGG16 state dict into the fc6 model; VisionWeightsError
    naming the first problems on missing / unexpected keys or shape mismatches."""
    if not isinstance(state, dict):
        raise VisionWeightsError(f"{source}: expected a state dict, got {type(state).__name__}")
    expected = model.state_dict()
    used = {k: v for k, v in state.items() if not k.startswith(_UNUSED_PREFIXES)}
    missing = [k for k in expected if k not in used]
    unexpected = [k for k in used if k not in expected]
    if missing or unexpected:
        raise VisionWeightsError(
            f"{source}: not a VGG16 state dict: missing keys {missing[:4]}"
            f"{'...' if len(missing) > 4 else ''}, unexpected keys {unexpected[:4]}"
            f"{'...' if len(unexpected) > 4 else ''}")
    for key, ref in expected.items():
        if tuple(used[key].shape) != tuple(ref.shape):
            raise VisionWeightsError(f"{source}: {key} has shape {tuple(used[key].shape)}, "
                                     f"VGG16 needs {tuple(ref.shape)}")
    model.load_state_dict(used, strict=True)


def _load_file(path: Path, source: str):
    torch = _torch()
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001 - torch raises many types for unreadable / unsafe files
        raise VisionWeightsError(f"{source}: cannot load {path} as a state dict "
                                 f"(torch.load weights_only): {exc}") from None
    model = _fc6_skeleton()
    load_state_dict_into(model, state, source)
    return model.eval()


def imagenet_weights_url() -> str:
    """torchvision's download URL of the VGG16 IMAGENET1K_V1 weights."""
    from torchvision.models import VGG16_Weights  # on demand, as torch

    return VGG16_Weights.IMAGENET1K_V1.url


def download_imagenet_weights(url: str | None = None) -> Path:
    """The ImageNet VGG16 file in the torch hub cache, downloaded from ``url`` (default
    torchvision's) when not there yet. torch.hub checks the sha256 prefix that the file name
    carries and writes through a temporary file, so a failed or corrupt download leaves
    nothing behind; VisionWeightsError (one line: the file and where to put it) if it fails."""
    torch = _torch()
    from torch.hub import HASH_REGEX, download_url_to_file  # on demand, as torch

    url = url or imagenet_weights_url()
    name = Path(urlparse(url).path).name
    dest = Path(torch.hub.get_dir()) / "checkpoints" / name  # = imagenet_cache_path() by default
    if dest.is_file():
        return dest
    match = HASH_REGEX.search(name)
    dest.parent.mkdir(parents=True, exist_ok=True)
    try:
        download_url_to_file(url, str(dest), hash_prefix=match.group(1) if match else None,
                             progress=False)
    except Exception as exc:  # noqa: BLE001 - URLError, HTTPError, hash mismatch (RuntimeError), OSError
        dest.unlink(missing_ok=True)
        reason = str(getattr(exc, "reason", exc)).splitlines()[0]
        raise VisionWeightsError(
            f"cannot download the ImageNet VGG16 weights from {url} ({reason}); put "
            f"torchvision's {name} at {dest} (TORCH_HOME chooses the folder), pass a state-dict "
            f"file, or use weights 'random'") from None
    return dest


def resolve_weights(weights: str) -> str:
    """'auto' -> 'imagenet' when cached, else 'random'; the others unchanged."""
    if weights != "auto":
        return weights
    return "imagenet" if imagenet_cache_path().is_file() else "random"


def weights_description(weights: str, seed: int = 0) -> str:
    """The manifests' description of resolved weights: 'imagenet:IMAGENET1K_V1',
    'file:<path>:sha256=<16 hex>' or 'random:seed=<n>'."""
    if weights == "random":
        return f"random:seed={seed}"
    if weights == "imagenet":
        return "imagenet:IMAGENET1K_V1"
    return f"file:{Path(weights)}:sha256={sha256_file(weights)[:16]}"


def check_weights(weights: str) -> None:
    """Refuse weights that cannot be used, before any work: 'auto' and 'random' always
    work, 'imagenet' is downloaded into the torch hub cache when missing, a file must load
    as a VGG16 state dict. VisionWeightsError (one line) otherwise."""
    if weights in ("auto", "random"):
        return
    if weights == "imagenet":
        download_imagenet_weights()
        return
    if not Path(weights).is_file():
        raise VisionWeightsError("no such file; allowed are auto, imagenet, random or an existing "
                                 "VGG16 state-dict file")
    try:
        _load_file(Path(weights), f"weights file {weights}")
    except VisionWeightsError as exc:
        raise VisionWeightsError(str(exc).splitlines()[0]) from None


def load_fc6_model(weights: str = "auto", seed: int = 0, precision: str = "fp32"):
    """The fc6 model (in ``precision``) and its `weights_description` for the manifest."""
    if precision not in PRECISIONS:
        raise VisionWeightsError(f"VGG16 precision {precision!r}: allowed are {', '.join(PRECISIONS)}")
    resolved = resolve_weights(weights)
    if weights == "auto" and resolved == "random":
        cache = imagenet_cache_path()
        warnings.warn(f"ImageNet VGG16 weights not cached at {cache}; using random weights "
                      f"(seed {seed}); to use the real ones, run with --vgg-weights imagenet "
                      f"where the network allows, or put torchvision's {cache.name} there",
                      stacklevel=2)
    if resolved == "random":
        model = build_fc6_model(seed, dtype=_torch().bfloat16 if precision == "bf16" else None)
    elif resolved == "imagenet":
        cache = imagenet_cache_path()
        model = _load_file(cache if cache.is_file() else download_imagenet_weights(), "imagenet weights")
    else:
        path = Path(resolved)
        if not path.is_file():
            raise VisionWeightsError(f"bad VGG16 weights {weights!r}: allowed are 'imagenet', "
                                     f"'random', 'auto' or an existing state-dict file")
        model = _load_file(path, f"weights file {path}")
    return with_precision(model, precision), weights_description(resolved, seed)


def cpu_supports_bf16() -> bool:
    """Whether this CPU computes bfloat16 natively (AMX or AVX512-BF16, from /proc/cpuinfo)."""
    try:
        flags = Path("/proc/cpuinfo").read_text()
    except OSError:
        return False
    return "amx_bf16" in flags or "avx512_bf16" in flags


def resolve_vgg_precision(precision: str) -> str:
    """The VGG16's precision: 'auto' -> 'bf16' where the CPU computes bfloat16 natively (AMX or
    AVX512-BF16), else 'fp32'; others unchanged. (The trainer's ``model.fused.resolve_precision``
    has its own 'auto': bf16 where the compiled recurrence uses AMX tiles.)"""
    if precision == "auto":
        return "bf16" if cpu_supports_bf16() else "fp32"
    if precision not in PRECISIONS:
        raise VisionWeightsError(f"VGG16 precision {precision!r}: allowed are auto, "
                                 f"{', '.join(PRECISIONS)}")
    return precision


def with_precision(model, precision: str):
    """The model in channels-last memory layout, its weights in bfloat16 for 'bf16'."""
    torch = _torch()
    model = model.to(memory_format=torch.channels_last)
    return model.to(torch.bfloat16) if precision == "bf16" else model.float()


# --------------------------------------------------------------------------------------
# Features
# --------------------------------------------------------------------------------------

def preprocess_frames(frames: np.ndarray, input_size: int = DEFAULT_INPUT_SIZE) -> np.ndarray:
    """RGB uint8 [N, H, W, 3] -> float32 [N, 3, input_size, input_size], ImageNet-normalised."""
    if input_size < MIN_INPUT_SIZE:
        raise ValueError(f"VGG16 input size {input_size} too small: allowed >= {MIN_INPUT_SIZE}")
    frames = np.asarray(frames)
    if frames.ndim != 4 or frames.shape[-1] != 3 or frames.dtype != np.uint8:
        raise ValueError(f"frames must be uint8 [N, H, W, 3] RGB, got {frames.dtype} {frames.shape}")
    if frames.shape[1:3] == (input_size, input_size):  # already sized (vision_views does it)
        resized = frames
    elif len(frames):
        interp = cv2.INTER_AREA if min(frames.shape[1:3]) >= input_size else cv2.INTER_LINEAR
        resized = np.stack([cv2.resize(f, (input_size, input_size), interpolation=interp) for f in frames])
    else:
        resized = np.zeros((0, input_size, input_size, 3), np.uint8)
    x = (resized.astype(np.float32) / 255.0 - IMAGENET_MEAN) / IMAGENET_STD
    return np.ascontiguousarray(x.transpose(0, 3, 1, 2))


def fc6_features(model, frames: np.ndarray, input_size: int = DEFAULT_INPUT_SIZE,
                 batch_size: int = DEFAULT_BATCH) -> np.ndarray:
    """fc6 activations float32 [N, 4096] of RGB frames uint8 [N, H, W, 3], computed in
    batches in the model's precision (its parameters' dtype) and channels-last layout, by
    ``vgg_fused``'s forward where oneDNN has it (bit for bit the model's own)."""
    torch = _torch()
    if batch_size < 1:
        raise ValueError(f"batch size must be >= 1, got {batch_size}")
    dtype = next(model.parameters()).dtype
    out = []
    with torch.inference_mode():
        forward = fused_forward(model, input_size, batch_size) or model  # the same numbers, faster
        for i in range(0, len(frames), batch_size):
            x = torch.from_numpy(preprocess_frames(frames[i:i + batch_size], input_size))
            x = x.to(dtype).contiguous(memory_format=torch.channels_last)
            out.append(forward(x).float().numpy())
    return np.concatenate(out) if out else np.zeros((0, FC6_DIM), np.float32)


# --------------------------------------------------------------------------------------
# PCA
# --------------------------------------------------------------------------------------

def _sign_fix(components: np.ndarray) -> np.ndarray:
    idx = np.argmax(np.abs(components), axis=1)
    signs = np.sign(components[np.arange(len(components)), idx])
    signs[signs == 0] = 1.0
    return components * signs[:, None]


@dataclass
class PCA:
    """mean [D], components [k, D] (rows orthonormal), explained_variance [k]."""

    mean: np.ndarray
    components: np.ndarray
    explained_variance: np.ndarray
    n_samples: int

    @property
    def n_components(self) -> int:
        return int(self.components.shape[0])

    def transform(self, x: np.ndarray) -> np.ndarray:
        """Project rows [N, D] onto the components: float32 [N, k]."""
        x = np.asarray(x, dtype=np.float64)
        if x.ndim != 2 or x.shape[1] != self.mean.shape[0]:
            raise ValueError(f"PCA expects rows of dimension {self.mean.shape[0]}, got {x.shape}")
        return ((x - self.mean) @ self.components.T).astype(np.float32)


def _check_k(n_components: int, n: int, d: int) -> None:
    if not 1 <= n_components <= min(n, d):
        raise ValueError(f"cannot fit {n_components} PCA components to {n} rows of dimension {d}: "
                         f"allowed 1..{min(n, d)}")


def fit_pca(x: np.ndarray, n_components: int = VI_DIM) -> PCA:
    """PCA of rows [N, D] held in memory (SVD of the centred data, float64)."""
    x = np.asarray(x, dtype=np.float64)
    if x.ndim != 2:
        raise ValueError(f"PCA needs rows [N, D], got shape {x.shape}")
    _check_k(n_components, x.shape[0], x.shape[1])
    mean = x.mean(axis=0)
    _, s, vt = np.linalg.svd(x - mean, full_matrices=False)
    var = s[:n_components] ** 2 / max(x.shape[0] - 1, 1)
    return PCA(mean, _sign_fix(vt[:n_components]), var, int(x.shape[0]))


class PCAAccumulator:
    """Streaming PCA: add row batches with `update`, then `fit` (top eigenvectors of the
    covariance: dense eigh up to 512 dims, Lanczos / ARPACK eigsh above).
    Memory is O(D^2) (128 MiB for fc6), independent of the number of rows.

    Each batch's Gram matrix is BLAS's symmetric rank-k update (``dsyrk``: the upper
    triangle only, half the products of ``x.T @ x``; its result equalled that upper triangle
    bit for bit on this machine's OpenBLAS); the lower triangle is mirrored once, in `fit`.
    The update is computed into one reused buffer (``beta`` 0: the same arithmetic as a
    fresh result, without faulting in 128 MiB of new pages per batch) and then added."""

    def __init__(self, dim: int):
        self.dim = int(dim)
        self.n = 0
        self._sum = np.zeros(self.dim)
        self._gram = np.zeros((self.dim, self.dim), order="F")  # the layout dsyrk returns
        self._batch_gram: np.ndarray | None = None  # dsyrk's output buffer; below the diagonal stays 0
        self._shift: np.ndarray | None = None  # first row: centring shift for stability

    def update(self, x: np.ndarray) -> None:
        x = np.asarray(x, dtype=np.float64)
        if x.ndim != 2 or x.shape[1] != self.dim:
            raise ValueError(f"expected rows [N, {self.dim}], got shape {x.shape}")
        if len(x) == 0:
            return
        if self._shift is None:
            self._shift = x[0].copy()
        xc = x - self._shift
        self.n += len(x)
        self._sum += xc.sum(axis=0)
        if self._batch_gram is None:
            self._batch_gram = np.zeros((self.dim, self.dim), order="F")
        # upper triangle of xc.T @ xc, overwritten in place (beta 0); below it stays 0
        batch = dsyrk(1.0, xc, beta=0.0, c=self._batch_gram, trans=1, overwrite_c=1)
        if batch is not self._batch_gram:  # scipy returns its own copy only for an unusable buffer
            self._batch_gram = batch
        self._gram += batch

    def _covariance(self, mean_c: np.ndarray, block: int = 256) -> np.ndarray:
        """The covariance, C-ordered, element for element what
        ``g = triu(G) + triu(G, 1).T; c = (g - n * outer(m, m)) / (n - 1); (c + c.T) / 2``
        gives, in one buffer (the update's, handed over) and passes over row blocks instead
        of nine 128 MiB temporaries: G's lower triangle is 0 and no entry is -0 (sums from
        +0), so ``G + G.T`` off the diagonal and ``G_ii + 0`` on it are the mirrored Gram;
        ``n * (m_i m_j)`` is symmetric, so c is exactly symmetric and (c + c.T) / 2 = c."""
        d = self.dim
        buf, self._batch_gram = self._batch_gram, None  # the next update starts a zeroed one
        cov = buf.T if buf is not None else np.empty((d, d))  # .T of the F-ordered buffer: C order
        gram = self._gram
        np.add(gram, gram.T, out=cov)
        cov[np.diag_indices(d)] = np.diagonal(gram) + 0.0
        scale = max(self.n - 1, 1)
        for i in range(0, d, block):
            rows = cov[i:i + block]
            outer = np.multiply.outer(mean_c[i:i + block], mean_c)
            outer *= self.n
            rows -= outer
            rows /= scale
        return cov

    def fit(self, n_components: int = VI_DIM) -> PCA:
        _check_k(n_components, self.n, self.dim)
        mean_c = self._sum / self.n
        cov = self._covariance(mean_c)
        if self.dim > _DENSE_EIGH_MAX_DIM and n_components < self.dim - 1:
            # Lanczos for the top components (seconds instead of a 4096^2 eigh's ~7 s);
            # the fixed start vector keeps it deterministic.
            vals, vecs = eigsh(cov, k=n_components, which="LA",
                               v0=np.full(self.dim, 1.0 / np.sqrt(self.dim)))
        else:
            vals, vecs = np.linalg.eigh(cov)
        order = np.argsort(vals)[::-1][:n_components]
        comps = _sign_fix(vecs[:, order].T)
        return PCA(mean_c + self._shift, comps, np.maximum(vals[order], 0.0), self.n)


def save_pca(path: Path | str, pca: PCA, weights: str = "", input_size: int = 0) -> Path:
    """Store a PCA (and the VGG weights / input size it belongs to) as an npz."""
    return write_npz(path, {
        "mean": pca.mean, "components": pca.components,
        "explained_variance": pca.explained_variance, "n_samples": np.int64(pca.n_samples),
        "weights": np.array(weights), "input_size": np.int64(input_size)})


@dataclass(frozen=True)
class StoredPCA:
    pca: PCA
    weights: str
    input_size: int


def load_pca(path: Path | str) -> StoredPCA:
    try:
        with np.load(path, allow_pickle=False) as z:
            pca = PCA(z["mean"], z["components"], z["explained_variance"], int(z["n_samples"]))
            return StoredPCA(pca, str(z["weights"]), int(z["input_size"]))
    except (OSError, KeyError, ValueError) as exc:
        raise EmilFormatError(f"cannot read vision PCA {path}: {exc}") from None
