"""A whole corpus: the sample database, the corpus manifest, packing, a synthetic corpus, info
and verification."""
