"""points.parquet (written beside points.csv when pyarrow is installed, as it is by the [dev] install): the same
table as points.csv, read back by pandas with the swept keys and seed as columns and the numbers exact."""

import csv

import pytest
import yaml


def test_points_parquet_is_the_points_csv_table(tmp_path):
    pd = pytest.importorskip("pandas")
    pytest.importorskip("pyarrow")
    cfg = tmp_path / "expl.yaml"
    cfg.write_text(
        yaml.safe_dump(
            {
                "seed": 3,
                "experiment": "single",
                "run": {"until": "coverage", "max_steps": 20000},
                "search": {"method": "beam", "n": 200},
                "output": {"plots": False},
                "sweep": {"grid": {"world.n_nodes": [8, 9]}, "seeds": 2},
            },
            sort_keys=False,
        )
    )
    from experiments import exploration

    out = tmp_path / "sw"
    # the driver's command line in this process (python -m experiments.exploration: tests/test_sweep_cli.py)
    assert exploration.main([str(cfg), "--out", str(out), "--quiet"]) == 0
    with open(out / "points.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    df = pd.read_parquet(out / "points.parquet")
    assert len(rows) == len(df) == 4 and list(df.columns) == list(rows[0])
    assert {"world.n_nodes", "seed"} <= set(df.columns)
    assert sorted(df["world.n_nodes"].tolist()) == [8, 8, 9, 9]
    for row, (_, rec) in zip(rows, df.iterrows()):
        for k, text in row.items():
            v = rec[k]
            if text == "":
                assert pd.isna(v), (k, v)  # empty cell: missing (None in a text column, NaN in a number one)
            elif isinstance(v, float):
                assert float(text) == v, (k, text, v)  # repr in the CSV: exact
            elif isinstance(v, (bool,)) or str(v) in ("True", "False"):
                assert text in ("True", "False", "true", "false") and text.lower() == str(v).lower(), (k, text, v)
            else:
                assert str(v) == text, (k, text, v)
