"""Hostile YAML / JSON rig and config files: bombs, deep nesting, huge numbers, duplicate keys, YAML 1.1's
surprises and stray byte order marks are refused at their line, in bounded memory, with one line and no traceback;
what a file says is what is read."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from hostile_kit import assert_one_line, run_cli
from rig_fakes import camera, two_sample_capture, write_lsi_rig

from lsi_tools.core.errors import SourceLayoutError
from lsi_tools.ingest.readers.lined import load_lined
from lsi_tools.ingest.readers.rigs import read_rig

RIG_HEAD = "lsi_rig: 1\nrig_id: trolley\ncameras:\n"
CAM = ("  - id: cam0\n    model: PINHOLE\n    width: 640\n    height: 480\n    params: [500.0, 500.0, 320.0, 240.0]\n"
       "    rig_from_cam: {q_wxyz: [1.0, 0.0, 0.0, 0.0], t: [0.0, 0.0, 0.0]}\n")


def refused(path: Path, line: int | None, *needles: str) -> None:
    with pytest.raises(SourceLayoutError) as e:
        read_rig(path)
    assert e.value.line == line, str(e.value)
    for n in needles:
        assert n in str(e.value), str(e.value)


def rig_args(tmp_path: Path, rig_text: str | bytes, name: str = "rig.yaml") -> list[object]:
    paths = two_sample_capture(tmp_path / "src", [camera("cam0")], [(0.5, "cam0", "a.jpg")])
    rig = paths["rig"].with_name(name)
    rig.write_bytes(rig_text if isinstance(rig_text, bytes) else rig_text.encode())
    return ["convert", "rig", "--rig", rig, "--trajectory", paths["trajectory"], "--images", paths["images"],
            tmp_path / "out", "-q"]


BOMB = ("a0: &a0 [x, x, x, x, x, x, x, x, x]\n"
        + "".join(f"a{i}: &a{i} [{', '.join([f'*a{i - 1}'] * 9)}]\n" for i in range(1, 9)))


def test_an_alias_bomb_as_rig_id_is_refused_at_the_first_anchor_in_bounded_memory(tmp_path):
    text = RIG_HEAD.replace("rig_id: trolley\n", "") + CAM + BOMB.replace("a8: &a8", "rig_id:")
    res = run_cli(*rig_args(tmp_path, text))
    assert_one_line(res, "rig.yaml:", "anchors and aliases are not read", code=1)
    assert res.peak_mb < 1024, res.peak_mb


@pytest.mark.parametrize("text, line, needle", [
    (RIG_HEAD + CAM + "extra: &x 1\n", 10, "the anchor &x"),
    (RIG_HEAD.replace("trolley", "*missing") + CAM, 2, "the alias *missing"),
    (RIG_HEAD + CAM.replace("    model: PINHOLE\n", "    <<: {model: PINHOLE}\n"), 5, "merge keys"),
    (RIG_HEAD.replace("trolley", "!!python/object/apply:os.system [echo hi]") + CAM, 2, "tag"),
    (RIG_HEAD.replace("trolley", "!!str 5:20") + CAM, 2, "tag"),
    (RIG_HEAD + CAM + "---\nlsi_rig: 1\n", 10, "one YAML document"),
    (RIG_HEAD + CAM + "? [a, b]\n: 1\n", 10, "a plain key"),
])
def test_anchors_aliases_merge_keys_tags_and_second_documents_are_refused_at_their_line(tmp_path, text, line,
                                                                                       needle):
    p = tmp_path / "rig.yaml"
    p.write_text(text)
    refused(p, line, needle)


@pytest.mark.parametrize("text, line", [
    (RIG_HEAD + CAM + "rig_id: other\n", 10),                                     # top level, last would win
    (RIG_HEAD + CAM.replace("    width: 640\n", "    width: 640\n    width: 64000\n"), 7),
    (RIG_HEAD + CAM.replace("t: [0.0", "t: [0.0, 0.0, 0.0], q_wxyz: [1.0, 0.0, 0.0, 0.0], t: [1.0"), 9),
    (RIG_HEAD + CAM + "1: a\n1.0: b\n", 11),                                       # equal keys, two spellings
])
def test_a_duplicate_key_is_refused_at_the_second(tmp_path, text, line):
    p = tmp_path / "rig.yaml"
    p.write_text(text)
    refused(p, line, "each key once")


def test_a_duplicate_key_in_json_is_refused_at_the_second(tmp_path):
    p = tmp_path / "rig.json"
    p.write_text('{"lsi_rig": 1,\n "rig_id": "a",\n "cameras": [],\n "rig_id": "b"}\n')
    refused(p, 4, "each key once", "'rig_id'")


@pytest.mark.parametrize("name, text", [
    ("rig.yaml", "a: " + "[" * 100_000 + "]" * 100_000 + "\n"),
    ("rig.yaml", "a: " + "{b: " * 100_000 + "1" + "}" * 100_000 + "\n"),
    ("rig.yaml", "- " * 100_000 + "x\n"),
    ("rig.yaml", "".join(" " * i + "a:\n" for i in range(3000)) + " " * 3000 + "1\n"),
    ("rig.json", "[" * 100_000 + "]" * 100_000),
    ("rig.json", '{"a": ' * 100_000 + "1" + "}" * 100_000),
])
def test_deep_nesting_is_refused_in_one_line(tmp_path, name, text):
    res = run_cli(*rig_args(tmp_path, text, name))
    assert_one_line(res, name, "nested at most 64 levels deep", code=1)
    assert res.peak_mb < 1024, res.peak_mb


def test_nesting_at_the_limit_is_read_and_one_deeper_is_refused(tmp_path):
    p = tmp_path / "a.yaml"
    p.write_text("[" * 64 + "]" * 64)
    doc = load_lined(p)
    for _ in range(63):
        doc = doc[0]
    assert doc == []
    p.write_text("[" * 65 + "]" * 65)
    with pytest.raises(SourceLayoutError, match="64 levels"):
        load_lined(p)


@pytest.mark.parametrize("name, text, line", [
    ("rig.yaml", RIG_HEAD.replace("lsi_rig: 1", "lsi_rig: " + "1" * 100_000) + CAM, 1),
    ("rig.yaml", RIG_HEAD + CAM.replace("640", "6" * 5000), 6),
    ("rig.yaml", RIG_HEAD + CAM.replace("500.0, 500.0", "0." + "0" * 1000 + "5, 500.0"), 8),
    ("rig.json", '{"lsi_rig": 1,\n"width": ' + "9" * 3000 + "}", 2),
])
def test_a_number_of_thousands_of_digits_is_refused_at_its_line(tmp_path, name, text, line):
    p = tmp_path / name
    p.write_text(text)
    with pytest.raises(SourceLayoutError) as e:
        load_lined(p)
    assert e.value.line == line and "a number of at most 400 characters" in str(e.value), str(e.value)


def test_a_100k_digit_int_through_the_cli_is_one_line(tmp_path):
    res = run_cli(*rig_args(tmp_path, RIG_HEAD.replace("trolley", "9" * 100_000) + CAM))
    assert_one_line(res, "rig.yaml:2", "a number of at most 400 characters", code=1)


# YAML 1.1 (PyYAML) would read each of these as a number, a bool or a date; here they are text as written.
SURPRISES = ["5:20", "1:00:00", "010", "0o10", "0x1F", "0b101", "1_000", "+0x10", "yes", "no", "on", "off", "y",
             "Yes", "2001-12-14", "2001-12-14 21:59:43.10 -5", "=", "01.5", "1e", ".", "+.5e", "0x", "1.2.3"]


@pytest.mark.parametrize("text", SURPRISES)
def test_yaml_1_1_surprises_are_strings_as_written(tmp_path, text):
    p = tmp_path / "a.yaml"
    p.write_text(f"v: {text}\nw: [{text}]\n")
    doc = load_lined(p)
    assert doc["v"] == text and type(doc["v"]) is str and doc["w"] == [text]


@pytest.mark.parametrize("text", ["5:20", "010", "0x1F", "1_000", "yes", "2001-12-14"])
def test_a_yaml_1_1_number_where_a_number_is_expected_is_refused_with_the_text(tmp_path, text):
    p = tmp_path / "rig.yaml"
    p.write_text(RIG_HEAD + CAM.replace("width: 640", f"width: {text}"))
    refused(p, 6, "'width'", repr(text))


def test_yes_is_not_a_bool(tmp_path):
    p = tmp_path / "rig.yaml"
    p.write_text(RIG_HEAD + CAM + "    is_ceiling: yes\n")
    refused(p, 10, "'is_ceiling': true or false", "'yes'")


@pytest.mark.parametrize("text, value", [
    ("12", 12), ("-3", -3), ("+4", 4), ("0", 0), ("-0", 0), ("1.5", 1.5), (".5", 0.5), ("5.", 5.0), ("1e3", 1000.0),
    ("2.5E+4", 25000.0), ("-1e-3", -0.001), ("true", True), ("False", False), ("TRUE", True), ("null", None),
    ("~", None), ("", None), ("'010'", "010"), ('"5:20"', "5:20"), ("cam0", "cam0"),
])
def test_the_plain_scalar_rule(tmp_path, text, value):
    p = tmp_path / "a.yaml"
    p.write_text(f"v: {text}\n")
    got = load_lined(p)["v"]
    assert got == value and type(got) is type(value)


def test_json_numbers_are_read_as_json_reads_them(tmp_path):
    doc = {"a": 1e5, "b": -0.0, "c": 12, "d": [1.5e-7, 100, -2], "e": "5:20", "f": "\u00e9\t/"}
    p = tmp_path / "a.json"
    p.write_text(json.dumps(doc).replace("100000.0", "1e5") + "\n")
    assert load_lined(p) == json.loads(p.read_text())


@pytest.mark.parametrize("text", ['{"a": NaN}', '{"a": Infinity}', '{"a": -Infinity}'])
def test_json_nan_and_infinity_are_not_json(tmp_path, text):
    p = tmp_path / "a.json"
    p.write_text(text)
    with pytest.raises(SourceLayoutError, match="not a JSON number"):
        load_lined(p)


@pytest.mark.parametrize("name", ["rig.yaml", "rig.json"])
def test_a_bom_at_the_start_is_read_and_one_elsewhere_is_refused_at_its_line(tmp_path, name):
    p = write_lsi_rig(tmp_path / name, [camera("cam0")])
    text = p.read_text()
    p.write_bytes(b"\xef\xbb\xbf" + text.encode())
    assert read_rig(p).camera_ids() == ["cam0"]
    lines = text.splitlines(keepends=True)
    k = next(i for i, s in enumerate(lines) if "cam0" in s)
    lines[k] = lines[k].replace("cam0", "\ufeffcam0")
    p.write_text("".join(lines))
    refused(p, k + 1, "byte order mark only at the start")


def test_a_file_over_the_size_limit_is_refused_before_it_is_read(tmp_path):
    p = tmp_path / "rig.yaml"
    p.write_text(RIG_HEAD + CAM + "#" + "x" * 5000 + "\n")
    res = run_cli(*rig_args(tmp_path, p.read_text()), env={"LSI_LIMIT_YAML_BYTES": "4096"})
    assert_one_line(res, "rig.yaml", "LSI_LIMIT_YAML_BYTES", code=1)


def test_a_control_character_is_refused_at_its_line(tmp_path):
    p = tmp_path / "rig.yaml"
    p.write_text(RIG_HEAD + CAM.replace("cam0", "cam\x010"))
    refused(p, 4, "valid YAML")


def test_a_document_of_too_many_values_is_refused_while_it_is_read(tmp_path):
    p = tmp_path / "rig.yaml"
    p.write_text(RIG_HEAD + "".join(f"  - {{id: c{i}, rig_from_cam: {{q_wxyz: [1, 0, 0, 0], t: [0, 0, 0]}}}}\n"
                                    for i in range(20_000)))
    res = run_cli(*rig_args(tmp_path, p.read_text()))
    assert_one_line(res, "rig.yaml:", "at most 200,000 values", "LSI_LIMIT_YAML_NODES", code=1)
    assert res.peak_mb < 1024 and res.wall_s < 30, (res.peak_mb, res.wall_s)
