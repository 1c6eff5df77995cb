"""The TOML schema reader shared by run.toml and pipeline.toml."""
import datetime as dt

import pytest

from beadflow.errors import InputError
from beadflow.tomlread import TomlReader, key_line

SCHEMA = {"a": {"x": True, "y": False, "when": False, "flag": False, "n": False}, "a.sub": {"z": False},
          "b": {"name": True}}
TEXT = """# a comment
[a]
x = "3 mm"
flag = true

  [a.sub]
  z = "1 s"

[b]
name = "hello"
"""


def reader(text=TEXT, path="conf.toml", **kw):
    return TomlReader.from_text(text, path, SCHEMA, optional=("a.sub",), **kw)


def test_line_of_a_key():
    assert key_line(TEXT, "a.x") == 3 and key_line(TEXT, "a.flag") == 4
    assert key_line(TEXT, "a.sub.z") == 7 and key_line(TEXT, "b.name") == 10
    assert key_line(TEXT, "b") == 9 and key_line(TEXT, "a.y") is None
    assert key_line('[t]\n"quoted key" = 1\nother.dotted = 2\n', "t.quoted key") == 2
    assert key_line('[t]\nother.dotted = 2\n', "t.other.dotted") == 2


def test_typed_values_and_defaults():
    r = reader(defaults={"a.y": 7})
    assert r.text("b.name") == "hello" and r.boolean("a.flag") is True and r.raw("a.y") == 7
    assert r.text("a.when", required=False) is None
    assert r.integer("a.y") == 7


def test_errors_name_file_line_and_key():
    with pytest.raises(InputError, match=r"conf.toml:4, key 'a.flag': expected a non-empty string"):
        reader().text("a.flag")
    with pytest.raises(InputError, match=r"conf.toml, key 'a.y': missing required key"):
        reader().raw("a.y")
    with pytest.raises(InputError, match=r"conf.toml:3, key 'a.x': expected true or false"):
        reader().boolean("a.x")
    with pytest.raises(InputError, match=r"conf.toml:5, key 'a.flagg': unknown key; did you mean 'flag'"):
        reader(TEXT.replace("flag = true", "flag = true\nflagg = 1"))
    with pytest.raises(InputError, match=r"conf.toml, key 'b': missing table \[b\]"):
        reader(TEXT.split("[b]")[0])
    with pytest.raises(InputError, match=r"conf.toml:3: malformed TOML"):
        TomlReader.from_text("[a]\nx = 1\ny = = 2\n", "conf.toml", SCHEMA)


def test_quantities_go_through_the_given_converter():
    seen = []

    def to_si(value, dimension, *, key, path, line):
        seen.append((value, dimension, key, str(path), line))
        if value == "bad":
            raise InputError("unknown unit", key=key, path=path, line=line)
        return 0.003

    r = reader(units=to_si)
    assert r.positive("a.x", "[length]") == 0.003 and seen == [("3 mm", "[length]", "a.x", "conf.toml", 3)]
    with pytest.raises(InputError, match=r"conf.toml:3, key 'a.x': unknown unit"):
        reader(TEXT.replace('"3 mm"', '"bad"'), units=to_si).quantity("a.x", "[length]")
    with pytest.raises(TypeError, match="no unit converter"):
        reader().quantity("a.x", "[length]")


def test_datetimes():
    r = TomlReader({"a": {"when": dt.datetime(2025, 3, 14, 10, 0)}, "b": {"name": "n"}}, "c.toml", SCHEMA, optional=("a.sub",))
    assert r.datetime("a.when") == dt.datetime(2025, 3, 14, 10, 0)
    r = TomlReader({"a": {"when": "2025-03-14 10:00:00"}, "b": {"name": "n"}}, "c.toml", SCHEMA, optional=("a.sub",))
    assert r.datetime("a.when") == dt.datetime(2025, 3, 14, 10, 0)
    with pytest.raises(InputError, match="ISO 8601"):
        TomlReader({"a": {"when": "soon"}, "b": {"name": "n"}}, "c.toml", SCHEMA, optional=("a.sub",)).datetime("a.when")
