"""The seed paper's study as a library: `matrix` (the cells, the budgets, each cell's Config and
its state on disk), `runner` (training and analysing the cells), `tables` (study.json / .md /
.html, the figures, export, rejudge). `python -m experiments.study` is its command."""
