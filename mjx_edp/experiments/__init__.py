"""The paper's experiments on our regenerated datasets: plans, runner, report.

- `tables`: which cells each table holds (Table 5 gym / ant-maze, Table 6, C.4 ablations);
- `paper`: the paper's D4RL numbers (Tables 4, 5, 6), for comparison only;
- `runner`: runs a table cell by cell, resumable, writing `results/metrics/<table>/*.json`;
- `summary`: what one finished cell's summary holds;
- `variants`: evaluation cells (saved checkpoints re-evaluated with other samplers);
- `report`, `figures`: `docs/RESULTS.md` and its pictures from the summaries alone.

    python -m mjx_edp.experiments run locomotion --steps 200000
    python -m mjx_edp.experiments report
"""
