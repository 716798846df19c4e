"""One EMIL sample folder: its clock, CSVs, wav, videos, boxes, features, manifest, the writer,
the reader and the per-sample rules."""
