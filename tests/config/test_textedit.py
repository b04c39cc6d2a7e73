"""flightapp.config.textedit: values rewritten in place, comments and layout kept, refusals clear."""

from __future__ import annotations

from flightapp.config.textedit import list_entry, mapping, set_value

DOC = """\
# header comment
vehicles:
  - id: astec   # first
    thrust: {max_thrust_n: 58.0, curve: 0.0}   # assumed
  - id: tarot
    thrust:
      max_thrust_n: 84.0
gains:
  # base gains
  base:
    k_r: 5.0      # 1/s
    kp_x: 2.0
  per_note: 1
m_hat: known
"""


def _lines() -> list[str]:
    return DOC.splitlines(keepends=True)


def test_set_value_keeps_indent_and_comment() -> None:
    lines = _lines()
    span = mapping(lines, ["gains", "base"])
    assert span is not None
    assert set_value(lines, span, "k_r", "6.5", "designed")
    assert set_value(lines, span, "kp_x", "3.0", "designed")
    out = "".join(lines)
    assert "    k_r: 6.5      # 1/s  # designed\n" in out
    assert "    kp_x: 3.0  # designed\n" in out
    changed = [a for a, b in zip(DOC.splitlines(), out.splitlines(), strict=True) if a != b]
    assert len(changed) == 2
    # a second write does not repeat the note
    assert set_value(lines, span, "k_r", "7.0", "designed")
    assert "".join(lines).count("designed") == 2


def test_blocks_are_found_by_path_and_by_id() -> None:
    lines = _lines()
    base = mapping(lines, ["gains", "base"])
    assert base is not None
    assert [ln.strip().split(":")[0] for ln in lines[base.start:base.end]] == ["k_r", "kp_x"]
    assert not set_value(lines, base, "per_note", "2")  # outside gains.base
    assert mapping(lines, ["gains", "nothing"]) is None
    astec = list_entry(lines, "astec")
    assert astec is not None
    assert set_value(lines, astec, "thrust", "{max_thrust_n: 50.00, curve: 0.100}")
    assert "{max_thrust_n: 50.00, curve: 0.100}   # assumed" in "".join(lines)
    tarot = list_entry(lines, "tarot")
    assert tarot is not None
    assert not set_value(lines, tarot, "thrust", "{}")  # a nested block is not a one-line value
    assert list_entry(lines, "nobody") is None
