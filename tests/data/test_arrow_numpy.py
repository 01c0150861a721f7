"""The pandas-free Arrow -> numpy conversions give what pyarrow's own conversions give."""

from __future__ import annotations

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sttrack.data import arrow_numpy


def _chunked(values: list, kind: pa.DataType, cuts: tuple[int, ...] = (), start: int = 0
             ) -> pa.ChunkedArray:
    """A chunked array of ``values[start:]``, cut into chunks at ``cuts``, each chunk a slice
    of a longer array (non-zero offsets, also within a byte of a bitmap)."""
    padded = [values[0] if values else None] * 3 + values + [None] * 2
    base = pa.array(padded, kind)
    bounds = [start, *cuts, len(values)]
    return pa.chunked_array([base.slice(3 + a, b - a) for a, b in zip(bounds[:-1], bounds[1:],
                                                                         strict=True)], kind)


def _assert_same(got: np.ndarray, want: np.ndarray) -> None:
    assert got.dtype == want.dtype and got.shape == want.shape
    if got.dtype == object:
        assert got.tolist() == want.tolist()
    else:
        np.testing.assert_array_equal(got, want)  # NaN == NaN here


CASES = [
    ("int8", pa.int8(), [1, -2, 3, 4, 5, 6, 7, 8, 9, 10]),
    ("int32 with nulls", pa.int32(), [1, None, 3, 4, 5, None, 7, 8, 9, 10]),
    ("int64", pa.int64(), [2**40, -1, 0, 5, 6, 7, 8, 9, 10, 11]),
    ("uint8 with nulls", pa.uint8(), [None, 255, 0, 1, 2, 3, 4, 5, None, 7]),
    ("float32", pa.float32(), [0.5, -1.25, 3.0, 0.0, 1e-3, 2.0, 3.0, 4.0, 5.0, 6.0]),
    ("float64 with nulls and nan", pa.float64(),
     [0.5, None, float("nan"), -0.0, 1e300, None, 3.0, 4.0, 5.0, None]),
    ("all null floats", pa.float64(), [None] * 10),
    ("bool", pa.bool_(), [True, False, True, True, False, False, True, False, True, True]),
    ("bool with nulls", pa.bool_(), [True, None, False, True, None, False, True, False, True, None]),
    ("string with nulls", pa.string(), ["a", "bb", None, "", "é", "a", "c", None, "d", "ee"]),
    ("large string", pa.large_string(), ["x", "yy", "x", "", "z", "x", "w", "v", "u", "t"]),
]


@pytest.mark.parametrize("layout", [((), 0), ((4,), 0), ((3, 7), 2), ((5, 5), 1)],
                         ids=["one chunk", "two chunks", "three chunks, sliced", "empty chunk"])
@pytest.mark.parametrize(("kind", "values"), [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_to_numpy_and_is_null_match_pyarrow(kind, values, layout):
    cuts, start = layout
    col = _chunked(values, kind, cuts, start)
    want = col.to_numpy()
    got = arrow_numpy.to_numpy(col)
    _assert_same(got, want)
    _assert_same(arrow_numpy.is_null(col), np.asarray(pc.is_null(col).to_pylist(), bool))
    assert got.flags.writeable and not np.shares_memory(got, want)
    for chunk in col.chunks:  # plain arrays too
        _assert_same(arrow_numpy.to_numpy(chunk), chunk.to_numpy(zero_copy_only=False))


def test_empty_columns_and_other_types():
    for kind in (pa.float64(), pa.int8(), pa.bool_(), pa.string()):
        empty = pa.chunked_array([], kind)
        _assert_same(arrow_numpy.to_numpy(empty), np.asarray(pa.array([], kind).to_numpy(
            zero_copy_only=False)))
    dates = pa.array([0, 1, None], pa.date32())  # not handled here: pyarrow converts it
    _assert_same(arrow_numpy.to_numpy(dates), dates.to_numpy(zero_copy_only=False))
    with pytest.raises(TypeError, match="numeric"):
        arrow_numpy.numbers(pa.array(["a"]))
    with pytest.raises(TypeError, match="boolean"):
        arrow_numpy.booleans(pa.array([1]))


@settings(max_examples=60, deadline=None)
@given(st.lists(st.one_of(st.none(), st.floats(allow_nan=False, width=32)), max_size=40),
       st.integers(0, 12), st.booleans())
def test_numbers_and_nulls_of_any_slice(values, start, as_bool):
    kind = pa.bool_() if as_bool else pa.float32()
    if as_bool:
        values = [None if v is None else v > 0 for v in values]
    start = min(start, len(values))
    cut = (start + len(values)) // 2
    col = _chunked(values, kind, (cut,), start)
    _assert_same(arrow_numpy.to_numpy(col), col.to_numpy())
    _assert_same(arrow_numpy.is_null(col), np.array([v is None for v in values[start:]], bool))


@pytest.mark.parametrize(("values", "cuts", "start", "target", "expected"), [
    (["seg0"] * 6, (), 0, "seg0", [True] * 6),
    (["seg0"] * 6, (2, 4), 1, "seg0", [True] * 5),
    (["seg0", "seg1", "seg0", "seg0"], (), 0, "seg0", [True, False, True, True]),
    (["seg0", "seg", "seg00", "seg0"], (1,), 0, "seg0", [True, False, False, True]),
    (["seg0", None, "seg0"], (), 0, "seg0", [True, False, True]),
    (["", "", "x"], (), 0, "", [True, True, False]),
    (["", None, ""], (), 0, "", [True, False, True]),
], ids=["uniform", "uniform sliced chunks", "one differs", "other lengths", "null",
        "empty value", "empty value and a null"])
def test_equals(values, cuts, start, target, expected):
    col = _chunked(values, pa.string(), cuts, start)
    assert [v == target for v in values[start:]] == expected
    assert arrow_numpy.equals(col, target).tolist() == expected
    assert arrow_numpy.equals(col.cast(pa.large_string()), target).tolist() == expected
    with pytest.raises(TypeError, match="string"):
        arrow_numpy.equals(pa.array([1]), "1")


def test_strings_are_python_str_objects():
    col = _chunked(["a", None, "ü"], pa.string(), (1,))
    got = arrow_numpy.strings(col)
    assert got.dtype == object and got.tolist() == ["a", None, "ü"]
    assert type(got[0]) is str


def test_list_values_follow_offsets_and_nulls():
    flat = np.arange(40, dtype=np.float64)
    lists = pa.FixedSizeListArray.from_arrays(pa.array(flat), 4)
    col = pa.chunked_array([lists.slice(1, 3), lists.slice(6, 2)])
    np.testing.assert_array_equal(arrow_numpy.list_values(col),
                                  flat.reshape(10, 4)[[1, 2, 3, 6, 7]])
    masked = pa.FixedSizeListArray.from_arrays(pa.array(flat[:12]), 4,
                                               mask=pa.array([False, True, False]))
    got = arrow_numpy.list_values(masked)
    assert np.isnan(got[1]).all()
    np.testing.assert_array_equal(got[[0, 2]], flat[:12].reshape(3, 4)[[0, 2]])
    ints = pa.FixedSizeListArray.from_arrays(pa.array(np.arange(6, dtype=np.int32)), 2)
    got = arrow_numpy.list_values(ints)
    assert got.dtype == np.int32 and got.tolist() == [[0, 1], [2, 3], [4, 5]]
    assert arrow_numpy.list_values(pa.chunked_array([], ints.type)).shape == (0, 2)
    with pytest.raises(TypeError, match="fixed-size list"):
        arrow_numpy.list_values(pa.array([1.0]))
