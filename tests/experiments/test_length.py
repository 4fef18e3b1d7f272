"""The training-length experiment's bookkeeping: validated rows of a run's curves.csv,
and the table of the runs beside the shipped seeds."""

from pathlib import Path

from experiments.length import COLUMNS, length_markdown, read_curve, record_name


def test_read_curve_keeps_the_validated_rows_as_numbers(tmp_path: Path) -> None:
    path = tmp_path / "curves.csv"
    path.write_text(
        "epoch,step,seconds,train_total,val_loss,legged/gt_auroc\n"
        "0,78,70.1,3.4,,\n"
        "2,234,210.5,1.9,2.9,0.95\n"
        "5,468,420.0,1.3,2.8,0.99\n"
    )
    curve = read_curve(path)
    assert [row["step"] for row in curve] == [234.0, 468.0]
    assert curve[-1]["legged/gt_auroc"] == 0.99


def test_table_has_the_shipped_seeds_then_each_run(tmp_path: Path) -> None:
    shipped = {"0": {key: 0.5 for key in COLUMNS.values()}}
    run = {
        "name": record_name(24, 1, False),
        "steps": 1872,
        "precision": "fp32",
        "train_s": 1800.0,
        "means": {key: 0.25 for key in COLUMNS.values()},
        "curve": [{"step": 1872.0, "val_loss": 2.5, "legged/gt_auroc": 0.99}],
    }
    md = length_markdown([run], shipped, 468)
    rows = [line for line in md.splitlines() if line.startswith("| ")][1:]
    assert rows[0].startswith("| shipped seed 0 | 468 | bf16 | – | 0.500 |")
    assert rows[1].startswith("| e24-seed1-fp32 | 1872 | fp32 | 30 | 0.250 |")
    curve_line = next(line for line in md.splitlines() if line.startswith("- e24-seed1-fp32"))
    # a number the run did not validate is printed as nan, not dropped
    assert "val loss 2.500" in curve_line and "legged 0.990" in curve_line
    assert "wheeled nan" in curve_line
