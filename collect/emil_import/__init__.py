"""``python -m collect import-emil SRC --out CORPUS``: a folder of NICO's real multimodal
recorder (knowledgetechnologyuhh/NICO-software, ``api/examples/multimodal_recording/``)
brought into a project corpus that ``python -m model train`` reads unchanged.

- ``source``: find and read the recorder's folder (the db rows, each sample's files);
- ``rules``: the one rule of EMIL's ``check_data_integrity.py`` the project's checks lack
  (repeated touch stamps); the others are ``collect.sample.checks``';
- ``frames``: each eye's full and table videos from PNG frames or the converted mp4s;
- ``importer``: the checks before any work, one project sample folder per valid sample,
  then the project's finishing steps.
"""
