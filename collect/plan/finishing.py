"""The corpus finishing steps and their order, run after the samples (``runner``) and by
``collect features``; each is idempotent and redone on every run, so a run killed during
them is simply finished by the next one:

1. the sample database, rebuilt from the complete sample folders in sample order
   (``sample_db.rebuild_db``);
2. vision, with visual features: fc6 per sample, one PCA over the corpus, ``vi`` in every
   features.npz, ``vision_pca.npz`` (``vision_step``; skipped when up to date);
3. the packed training sets (``collect.corpus.packing``);
4. the corpus ``manifest.json`` (``corpus_manifest``), last: its presence says the corpus is
   finished;
5. with --plots, the overview figures (``plots``).
"""
from __future__ import annotations

import json
import sys

from collect.corpus.corpus_manifest import write_corpus_manifest
from collect.corpus.packing import pack_corpus
from collect.corpus.sample_db import rebuild_db
from collect.export.plots import write_plots
from collect.language import vocabulary as catalog_vocabulary
from collect.layout import SETTINGS_FILE, list_sample_dirs, state_path
from collect.plan.vision_step import run_vision_step


def finish_corpus(plan, quiet: bool = False, missing: list[str] = (), feed=None) -> str | None:
    """Run the finishing steps of ``plan`` (a CorpusPlan) in order; returns the vision
    weights description (None without visual features or samples). ``feed``: the run's
    ``vision_feed.FC6Feed``, the PCA's accumulation done while the samples recorded."""
    corpus = plan.out
    say = (lambda s: None) if quiet else (lambda s: print(s, file=sys.stderr))
    rebuild_db(corpus)
    if not list_sample_dirs(corpus):
        return None
    vision = plan.vision()
    if vision is not None:
        run_vision_step(corpus, vision, plan.vgg_weights, plan.vgg_precision, workers=plan.workers, progress=say,
                        feed=feed)
    say("packing the training sets")
    settings = json.loads(state_path(corpus, SETTINGS_FILE).read_text())
    vocab = catalog_vocabulary(settings["objects"], settings["actions"], teacher=True)
    pack_corpus(corpus, plan.seed, vocab, sm_key=plan.packed_sm, with_vi=plan.features,
                teacher=plan.teacher_data)
    write_corpus_manifest(corpus, settings, vocab, vision, missing=sorted(missing))
    if plan.plots:
        write_plots(corpus)
    return vision.weights if vision is not None else None
