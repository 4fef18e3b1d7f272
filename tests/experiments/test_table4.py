"""Table IV's bookkeeping: mean ± sd per variant over the seeds found, and the note that
says which runs trained under bf16 autocast and which in fp32."""

import json
from pathlib import Path

from experiments.table4 import (
    COLUMNS,
    collect,
    precision_note,
    result_path,
    table_markdown,
)


def _write(
    results: Path, variant: str, seed: int, value: float, bf16: bool | None, command: str = ""
) -> None:
    record: dict[str, object] = {"variant": variant, "seed": seed, "command": command}
    record["means"] = {key: value for key in COLUMNS.values()}
    if bf16 is not None:
        record["bf16"] = bf16
    path = result_path(results, variant, seed)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(record))


def test_records_without_the_key_count_as_bf16(tmp_path: Path) -> None:
    _write(tmp_path, "concat", 0, 0.5, None, "python experiments/table4.py --out m")
    _write(tmp_path, "concat", 1, 0.6, True)
    assert precision_note(tmp_path, 3) == "Every variant run trained under bf16 autocast."


def test_records_without_the_key_read_their_command_line(tmp_path: Path) -> None:
    _write(tmp_path, "concat", 2, 0.5, None, "python experiments/table4.py --no-bf16")
    assert precision_note(tmp_path, 3) == "Precision per (variant, seed) run: fp32: concat 2."


def test_mixed_precision_is_named_per_run(tmp_path: Path) -> None:
    _write(tmp_path, "concat", 0, 0.5, None)
    _write(tmp_path, "concat", 2, 0.7, False)
    _write(tmp_path, "global", 2, 0.1, False)
    assert precision_note(tmp_path, 3) == (
        "Precision per (variant, seed) run: bf16: concat 0; fp32: concat 2, global 2."
    )


def test_table_has_mean_sd_over_the_seeds_found(tmp_path: Path) -> None:
    _write(tmp_path, "concat", 0, 0.5, None)
    _write(tmp_path, "concat", 2, 0.7, False)
    md = table_markdown(collect(tmp_path, 3), 3, ["a note"])
    row = next(line for line in md.splitlines() if "Concatenation" in line)
    # mean 0.6, sample sd of (0.5, 0.7) = 0.1414
    assert row.startswith("| Conditioning: Concatenation | 2/3 | 0.600 ± 0.141 |")
    assert "| Conditioning: Global modulation | 0/3 |" in md
    assert md.rstrip().endswith("a note")
