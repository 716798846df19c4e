"""A small recorded corpus is pinned file by file: same seed, same corpus bytes.

Reorganising the corpus code (the writer, the atomic-file helper, the layout, the finishing
steps, the packages) must not change a corpus. This records the
``tiny_corpus`` of ``conftest.TINY_CORPUS_ARGS`` (2 samples at 48x36 with the teacher camera,
visual features, the database, the fc6 cache, the PCA and both packed sets) and compares a
digest of every file with the reference ``tests/data/corpus_identity.json`` (written at
commit 280755b).

What is normalised, and why (nothing else is):

- ``code_fingerprint`` and ``software_version`` in meta.json and the manifests: they identify
  the software build (a hash of the sources), not the data; both are replaced by a placeholder;
- the sha256 that a manifest lists for a meta.json or a sample's manifest.json (they change
  with the fingerprint): replaced by a placeholder naming the file, which is compared itself;
- the packed sets are compared by content (array names, dtypes, shapes and bytes): their zip
  headers carry the write time;
- left out: ``.collect/timings/`` (wall-clock seconds) and ``.collect/vision.json`` (the
  digests of the sample manifests the vision step saw, fingerprint-dependent).

Everything else is compared byte for byte. A change that is *meant* to alter corpora (or a
platform whose floating point differs) regenerates the reference:
``PYTHONPATH=. python tests/test_corpus_identity.py --write``.
"""
from __future__ import annotations

import hashlib
import json
import re
import sys
from pathlib import Path

import numpy as np
from cpu_class import pin

REFERENCE = pin("corpus_identity", ".json")  # one pin per class of CPU (tests/cpu_class.py)
LEFT_OUT = (".collect/timings/", ".collect/vision.json")
BUILD_FIELDS = re.compile(r'("(?:code_fingerprint|software_version)": )"[^"]*"')


def _sha(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def _packed_content(path: Path) -> str:
    """A digest of every array of a packed set (dtype, shape and bytes), not of the zip."""
    with np.load(path, allow_pickle=False) as z:
        arrays = {name: f"{z[name].dtype.str}{z[name].shape}:{_sha(np.ascontiguousarray(z[name]).tobytes())}"
                  for name in z.files}
    return "content:" + _sha(json.dumps(arrays, sort_keys=True).encode())


def corpus_digests(corpus: Path) -> dict[str, str]:
    """relative path -> digest of every file of the corpus, normalised as the docstring says."""
    files = {p.relative_to(corpus).as_posix(): p for p in sorted(corpus.rglob("*")) if p.is_file()}
    files = {rel: p for rel, p in files.items() if not rel.startswith(LEFT_OUT)}
    build_dependent = {_sha(p.read_bytes()): rel for rel, p in files.items()
                       if p.name in ("meta.json", "manifest.json")}
    out = {}
    for rel, p in files.items():
        if rel.startswith("packed/") and p.suffix == ".npz":
            out[rel] = _packed_content(p)
            continue
        data = p.read_bytes()
        if p.suffix == ".json":
            text = BUILD_FIELDS.sub(r'\1"<build>"', data.decode("utf-8"))
            text = re.sub(r"\b[0-9a-f]{64}\b",
                          lambda m: f"<sha256 of {build_dependent[m.group(0)]}>"
                          if m.group(0) in build_dependent else m.group(0), text)
            data = text.encode("utf-8")
        out[rel] = _sha(data)
    return out


def test_tiny_corpus_matches_the_reference(tiny_corpus):
    from conftest import TINY_CORPUS_ARGS

    want = json.loads(REFERENCE.read_text())
    assert want["args"] == TINY_CORPUS_ARGS, "the reference was recorded with other arguments"
    got = corpus_digests(tiny_corpus)
    assert sorted(got) == sorted(want["files"]), "the corpus holds other files than the reference"
    differ = [rel for rel in want["files"] if got[rel] != want["files"][rel]]
    assert differ == []


if __name__ == "__main__" and "--write" in sys.argv:
    import tempfile

    from conftest import TINY_CORPUS_ARGS

    from collect.cli import main

    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "corpus"
        assert main(["run", "--out", str(out), *TINY_CORPUS_ARGS]) == 0
        doc = {"args": TINY_CORPUS_ARGS, "files": corpus_digests(out)}
    REFERENCE.write_text(json.dumps(doc, indent=1) + "\n")
    print(f"wrote {REFERENCE} ({len(doc['files'])} files)")
