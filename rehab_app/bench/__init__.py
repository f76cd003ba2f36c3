"""Benchmarks: controllers compared over a population, and the engine's speed.

``rehab-app bench controllers`` (:mod:`rehab_app.bench.controllers`) runs every
controller on every shipped protocol for a reproducible population of subjects and
writes a Markdown table, a CSV of every run, a JSON record and box plots.

``rehab-app bench speed`` (:mod:`rehab_app.bench.speed`) measures the headless session
against a plain MuJoCo peer loop (:mod:`rehab_app.bench.peer`), where the engine's time
goes, a 100-subject population through ``rehab-app sweep``, the first run's compilation
and the live loop's lag with clients connected (:mod:`rehab_app.bench.live`).

Both print each measured figure and write Markdown and JSON into ``--out``
(``bench-out/`` by default). MuJoCo is optional (``pip install 'rehab_app[bench]'``).
"""
