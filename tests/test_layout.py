"""Layouts: the record dtype's fields sit at the packed array's offsets, read through
``record_view`` in numpy and in numba code (nested layouts as sub-records, writes going
to the array); the packer's and the view's checks."""

from __future__ import annotations

import pickle

import numba
import numpy as np
import pytest

from trav_env.envs.kernel import EPISODE, INFO, STATE
from trav_env.layout import Layout, record_view
from trav_env.physics import PERIOD, PHYSICS

INNER = Layout("inner", [("a", 1), ("pair", 2), ("b", 1)])
OUTER = Layout("outer", [("x", 1), ("inner", INNER), ("weights", 3), ("y", 1)])
_OUTER_DTYPE = OUTER.dtype


@numba.njit
def _read_and_write(array):
    r = record_view(array, _OUTER_DTYPE)
    got = np.array([r.x, r.inner.a, r.inner.pair[0], r.inner.pair[1], r.inner.b, r.y])
    r.inner.b = -1.0
    r.weights[2] = -2.0
    r.y = -3.0
    return got


def _packed() -> np.ndarray:
    # distinct values, in an order other than the layout's, so a shifted field shows
    return OUTER.pack(
        y=8.0,
        weights=[5.0, 6.0, 7.0],
        inner=INNER.pack(pair=[2.0, 3.0], b=4.0, a=1.0),
        x=0.0,
    )


def test_the_dtype_has_the_layouts_offsets_and_size():
    assert OUTER.dtype.itemsize == 8 * OUTER.size == 8 * 9
    assert OUTER.sizes == {"x": 1, "inner": 4, "weights": 3, "y": 1}
    for name in OUTER.names:
        assert OUTER.dtype.fields[name][1] == 8 * getattr(OUTER.at, name)
    assert OUTER.dtype["inner"] == INNER.dtype
    assert OUTER.dtype["weights"].shape == (3,)
    assert OUTER.dtype["x"] == np.float64


def test_a_packed_array_viewed_as_the_record_reads_back_each_field():
    array = np.concatenate([_packed(), [99.0]])  # a longer row: the header comes first
    record = record_view(array, OUTER.dtype)
    assert record["x"] == 0.0 and record["y"] == 8.0
    assert record["weights"].tolist() == [5.0, 6.0, 7.0]
    assert record["inner"]["a"] == 1.0 and record["inner"]["b"] == 4.0
    assert record["inner"]["pair"].tolist() == [2.0, 3.0]
    record["y"] = -3.0
    assert array[8] == -3.0 and array[9] == 99.0
    assert OUTER.read(array)["inner"].tolist() == [1.0, 2.0, 3.0, 4.0]


@pytest.mark.parametrize("layout", [PHYSICS, PERIOD, EPISODE, STATE, INFO], ids=lambda l: l.name)
def test_the_packages_layouts_read_back_every_packed_entry(layout):
    values = np.arange(1.0, layout.size + 1.0)  # entry k holds k + 1
    fields = layout.read(values)
    record = record_view(layout.pack(**fields), layout.dtype)
    for name in layout.names:
        assert np.ravel(record[name].tolist()).tolist() == np.ravel(fields[name]).tolist(), name


def test_numba_reads_and_writes_the_fields_on_the_arrays_memory():
    array = np.concatenate([_packed(), [99.0]])
    assert _read_and_write(array).tolist() == [0.0, 1.0, 2.0, 3.0, 4.0, 8.0]
    assert array.tolist() == [0.0, 1.0, 2.0, 3.0, -1.0, 5.0, 6.0, -2.0, -3.0, 99.0]


def test_a_short_strided_or_non_float64_array_is_refused():
    for bad in (np.zeros(OUTER.size - 1), np.zeros(2 * OUTER.size)[::2], np.zeros(9, np.float32)):
        with pytest.raises(ValueError, match="1-d C-contiguous float64 array of at least 9"):
            record_view(bad, OUTER.dtype)
    with pytest.raises(ValueError, match="shorter than the record"):
        _read_and_write(np.zeros(OUTER.size - 1))
    with pytest.raises(numba.core.errors.TypingError, match="C-contiguous"):
        _read_and_write(np.zeros(2 * OUTER.size)[::2])


def test_a_nested_layout_of_one_entry_packs_as_an_array():
    one = Layout("one", [("v", 1)])
    layout = Layout("holder", [("one", one), ("w", 1)])
    assert layout.pack(one=[2.0], w=3.0).tolist() == [2.0, 3.0]
    assert layout.dtype.fields["w"][1] == 8


def test_a_layout_pickles_with_its_nested_layouts():
    copy = pickle.loads(pickle.dumps(OUTER))
    assert copy.dtype == OUTER.dtype and copy.at == OUTER.at


@pytest.mark.parametrize(
    ("fields", "match"),
    [
        ([("a", 1), ("a", 2)], "unique"),
        ([("size", 1)], "unique"),
        ([("a", 0)], "field 'a' has size 0"),
    ],
)
def test_bad_fields_raise(fields, match):
    with pytest.raises(ValueError, match=match):
        Layout("bad", fields)


def test_pack_names_missing_and_unknown_fields():
    with pytest.raises(ValueError, match=r"missing \['y'\], unknown \['z'\]"):
        OUTER.pack(x=0.0, inner=np.zeros(4), weights=np.zeros(3), z=1.0)
