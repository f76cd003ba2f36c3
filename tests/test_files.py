"""JSON as the project writes it: round trips exactly, strings untouched; files written
atomically get the mode any new file gets (the user's umask)."""

from __future__ import annotations

import json
import math
import os
import stat

import pytest
from hypothesis import given
from hypothesis import strategies as st

from rehab_app.files import dumps_json, write_json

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


@pytest.fixture(params=[0o022, 0o027, 0o002])
def user_umask(request):
    """Run the test under this umask (restored afterwards)."""
    before = os.umask(request.param)
    yield request.param
    os.umask(before)


def test_a_file_written_atomically_gets_the_mode_any_new_file_gets(tmp_path, user_umask):
    write_json(tmp_path / "a.json", {"a": 1})
    with open(tmp_path / "plain.txt", "w") as f:
        f.write("x")
    expected = 0o666 & ~user_umask
    assert stat.S_IMODE((tmp_path / "a.json").stat().st_mode) == expected
    assert stat.S_IMODE((tmp_path / "plain.txt").stat().st_mode) == expected
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []


def test_every_file_of_a_run_folder_has_the_users_mode(tmp_path, user_umask):
    """One policy for a run folder: session.json and metrics.json (written through a
    temporary file) as samples.csv (opened directly): the user's umask."""
    from rehab_app.engine.runner import run_session
    from tests.conftest import short_session

    result = run_session(short_session(duration_s=0.3), runs_dir=tmp_path, keep_samples=False)
    modes = {p.name: stat.S_IMODE(p.stat().st_mode) for p in result.run_dir.iterdir()}
    assert modes == dict.fromkeys(("session.json", "metrics.json", "samples.csv"),
                                  0o666 & ~user_umask)
