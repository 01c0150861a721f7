from __future__ import annotations

import copy
import math

import pytest

from sttrack.errors import InputError
from sttrack.report.tables import table_i, table_ii
from tests.report.scenes import paper_results


def _two() -> dict:
    res = paper_results()
    return {"KF": res["KF"], "STT": res["STT"]}


def test_table_i_markdown_rows_are_percent_with_best_in_bold():
    lines = table_i(_two()).splitlines()
    assert lines[0] == ("| Tracker | Vehicle S-MOTA↑ | Vehicle MOTA↑ | Vehicle FP↓ | Vehicle Miss↓ | "
                        "Vehicle Mismatch↓ | Pedestrian S-MOTA↑ | Pedestrian MOTA↑ | Pedestrian FP↓ | "
                        "Pedestrian Miss↓ | Pedestrian Mismatch↓ |")
    assert lines[1] == "|:---|" + "---:|" * 10
    # Columns where both trackers tie (0.10, 29.6) mark nobody.
    assert lines[2] == ("| KF | 34.6 | 56.5 | 10.6 | 32.8 | 0.10 | 41.8 | 59.7 | **10.1** | 29.6 "
                        "| 0.50 |")
    assert lines[3] == ("| STT | **48.0** | **58.2** | **10.4** | **31.3** | 0.10 | **55.2** | "
                        "**59.9** | 10.2 | 29.6 | **0.30** |")
    assert len(lines) == 4


@pytest.mark.parametrize(
    ("value", "key", "shown"),
    [
        pytest.param(0.56549, "mota", "56.5", id="rounds to one decimal"),
        pytest.param(-0.1234, "mota", "-12.3", id="negative MOTA"),
        pytest.param(0.00126, "mismatch", "0.13", id="mismatch two decimals"),
        pytest.param(None, "s_mota", "-", id="null value"),
        pytest.param(math.nan, "fp", "-", id="NaN value"),
    ],
)
def test_table_i_cell_formatting(value, key, shown):
    res = {"A": copy.deepcopy(paper_results()["KF"])}
    res["A"]["classes"]["vehicle"][key] = value
    row = table_i(res, classes=["vehicle"]).splitlines()[2].split(" | ")
    col = {"s_mota": 1, "mota": 2, "fp": 3, "miss": 4, "mismatch": 5}[key]
    assert row[col].strip(" |") == shown
    assert "**" not in table_i(res)  # one tracker: nothing to compare
    assert "**" not in table_i({"A": res["A"], "B": res["A"]})  # all tie: nothing marked


def test_cyclist_column_only_when_present_and_missing_class_is_a_dash():
    res = _two()
    assert "Cyclist" not in table_i(res)
    res["STT"] = copy.deepcopy(res["STT"])
    res["STT"]["classes"]["cyclist"] = copy.deepcopy(res["STT"]["classes"]["pedestrian"])
    lines = table_i(res).splitlines()
    assert lines[0].count("Cyclist") == 5
    assert lines[2].endswith("| - | - | - | - | - |")  # KF has no cyclist results
    del res["KF"]["classes"]["pedestrian"]
    assert table_i(res).splitlines()[2].split(" | ")[6:11] == ["-"] * 5


def test_table_i_text_is_aligned_with_class_groups_and_stars():
    text = table_i(_two(), fmt="text").splitlines()
    assert "Vehicle (%)" in text[0] and "Pedestrian (%)" in text[0]
    assert text[1].split() == ["Tracker", "S-MOTA↑", "MOTA↑", "FP↓", "Miss↓", "Mismatch↓"] * 1 + [
        "S-MOTA↑", "MOTA↑", "FP↓", "Miss↓", "Mismatch↓"]
    assert set(text[2]) == {"-", " "}
    assert text[3].split() == ["KF", "34.6", "56.5", "10.6", "32.8", "0.10", "41.8", "59.7", "10.1*",
                               "29.6", "0.50"]
    assert text[4].split()[1] == "48.0*"
    # Right-aligned numbers: every row ends at the same column.
    assert len({len(line) for line in text[1:]}) == 1


def test_table_ii_rows_are_tracker_by_class_with_counts_and_best_per_class():
    lines = table_ii(paper_results()).splitlines()
    assert lines[0].startswith("| Tracker | Class | MOTP_vel static↓ | MOTP_vel slow↓ | MOTP_vel fast↓ "
                               "| MOTP_vel all↓ | \\|MOTP_vel\\|↓ | MOTP_acc static↓")
    rows = [[c.strip() for c in line.strip("|").split("|")] for line in lines[2:]]
    assert [r[:2] for r in rows] == [["KF", "Vehicle"], ["state-head", "Vehicle"], ["STT", "Vehicle"],
                                     ["KF", "Pedestrian"], ["state-head", "Pedestrian"],
                                     ["STT", "Pedestrian"]]
    assert rows[0][2:] == ["0.117", "0.271", "0.260", "0.176", "1890", "0.217", "0.683", "0.665",
                           "0.418", "25050"]
    assert rows[1][2] == "**0.016**" and rows[2][6] == "**794**"
    # best within the pedestrian block, not across classes
    assert rows[3][6] == "**25**" and rows[5][6] == "39"
    # ties (0.155 twice) are both bold
    assert rows[4][8] == rows[5][8] == "**0.155**"


def test_table_ii_text_and_missing_bins():
    res = _two()
    res["STT"] = copy.deepcopy(res["STT"])
    res["STT"]["classes"]["vehicle"]["motp_s"]["velocity"]["fast"] = None
    text = table_ii(res, fmt="text").splitlines()
    assert "MOTP_vel (m/s)" in text[0] and "MOTP_acc (m/s²)" in text[0]
    stt_vehicle = text[4].split()
    assert stt_vehicle[:2] == ["STT", "Vehicle"] and stt_vehicle[4] == "-"


@pytest.mark.parametrize(
    ("damage", "message"),
    [
        pytest.param(lambda r: r.pop("classes"), "no 'classes'", id="no classes"),
        pytest.param(lambda r: r["classes"]["vehicle"].pop("s_mota"), "classes.vehicle.s_mota",
                     id="missing key"),
        pytest.param(lambda r: r["classes"]["vehicle"].update(mota="high"), "not a number",
                     id="string value"),
    ],
)
def test_malformed_results_are_input_errors(damage, message):
    res = copy.deepcopy(paper_results())
    damage(res["KF"])
    with pytest.raises(InputError, match=message):
        table_i(res)


def test_unknown_format():
    with pytest.raises(ValueError, match="fmt"):
        table_i(_two(), fmt="html")  # type: ignore[arg-type]
