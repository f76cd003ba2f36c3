"""JSON as the project writes it: round trips exactly, strings untouched."""

from __future__ import annotations

import json
import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from rehab_app.files import dumps_json

JSON = st.recursive(
    st.none() | st.booleans() | st.integers(-10**12, 10**12)
    | st.floats(allow_nan=False, allow_infinity=False) | st.text(),
    lambda children: st.lists(children, max_size=5)
    | st.dictionaries(st.text(max_size=8), children, max_size=5),
    max_leaves=25,
)


def test_text_that_looks_like_a_list_is_kept_as_typed():
    data = {"note": "angles [10,   20]", "names": ["a b", "c  d"], "values": [10, 20]}
    text = dumps_json(data)
    assert json.loads(text) == data
    assert '"angles [10,   20]"' in text and '"values": [10, 20]' in text


def test_lists_of_numbers_stay_on_one_line_and_the_rest_is_indented():
    text = dumps_json({"q": [0.5, -1, None, True], "rows": [[1, 2], [3]], "empty": []})
    assert text == ('{\n  "q": [0.5, -1, null, true],\n  "rows": [\n    [1, 2],\n    [3]\n'
                    '  ],\n  "empty": []\n}\n')


@pytest.mark.slow
@given(JSON)
def test_any_json_value_round_trips(data):
    assert json.loads(dumps_json(data)) == data


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_nan_and_inf_are_refused(bad):
    with pytest.raises(ValueError):
        dumps_json({"x": [bad]})
