from dataclasses import dataclass, field

import pytest

from ptm_drake.config import MAX_YAML_DEPTH, ConfigError, config_from_dict, config_to_dict, load_config, short


@dataclass(frozen=True)
class Inner:
    gain: float = 1.0
    names: tuple[str, ...] = ()

    def __post_init__(self):
        if self.gain < 0:
            raise ValueError("gain must be >= 0")


@dataclass(frozen=True)
class Outer:
    period: float = 0.1
    count: int = 3
    flag: bool = False
    band: tuple[float, float] = (0.0, 1.0)
    options: tuple[tuple[str, object], ...] = ()
    inner: Inner = field(default_factory=Inner)


def test_overrides_nested_and_coerces():
    dut = config_from_dict(Outer, {"period": 1, "inner": {"gain": 2, "names": ["a"]}, "options": {"step": 0.2},
                                   "band": [0.5, 2]})
    assert dut.period == 1.0 and isinstance(dut.period, float)
    assert dut.inner == Inner(2.0, ("a",)) and dut.options == (("step", 0.2),) and dut.band == (0.5, 2.0)
    assert config_from_dict(Outer, config_to_dict(dut)) == dut


@pytest.mark.parametrize("data, key, reason", [
    ({"perod": 1}, "perod", "unknown key"),
    ({"count": 1.5}, "count", "expected an integer"),
    ({"flag": "yes"}, "flag", "expected true or false"),
    ({"inner": {"gain": -1}}, "inner", "gain must be >= 0"),
    ({"inner": {"bad": 1}}, "inner.bad", "unknown key"),
    ({"band": [1, 2, 3]}, "band", "expected 2 values"),
])
def test_errors_name_the_key(data, key, reason):
    with pytest.raises(ConfigError) as info:
        config_from_dict(Outer, data, source="cfg.yaml")
    assert info.value.key == key and reason in str(info.value) and str(info.value).startswith("cfg.yaml: ")


def test_load_config_from_yaml(tmp_path):
    path = tmp_path / "c.yaml"
    path.write_text("period: 0.5\ninner:\n  gain: 3\n")
    assert load_config(Outer, path) == Outer(period=0.5, inner=Inner(gain=3.0))
    path.write_text("period: [")
    with pytest.raises(ConfigError, match="not valid YAML"):
        load_config(Outer, path)
    with pytest.raises(ConfigError, match="cannot read"):
        load_config(Outer, tmp_path / "missing.yaml")


def test_an_offending_value_is_quoted_as_a_short_excerpt(tmp_path):
    """A YAML alias bomb (9**8 items when expanded) is neither expanded nor printed whole."""
    names = "abcdefgh"
    nodes = ['&a [1, 1, 1, 1, 1, 1, 1, 1, 1]'] + [f"&{names[i]} [" + ", ".join([f"*{names[i - 1]}"] * 9) + "]"
                                                  for i in range(1, 8)]
    path = tmp_path / "bomb.yaml"
    path.write_text("period: [" + ", ".join(nodes) + "]\n")
    with pytest.raises(ConfigError) as info:
        load_config(Outer, path)
    assert "period" in str(info.value) and len(info.value.reason) < 100
    assert len(short(list(range(10**6)))) <= 60 and short("x" * 10**7).startswith("'xxx")
    assert short(1.5) == "1.5"


def test_deep_yaml_is_refused_in_one_line(tmp_path):
    path = tmp_path / "deep.yaml"
    path.write_text("inner: " + "{a: " * (MAX_YAML_DEPTH + 1) + "1" + "}" * (MAX_YAML_DEPTH + 1) + "\n")
    with pytest.raises(ConfigError, match=f"nested deeper than {MAX_YAML_DEPTH} levels") as info:
        load_config(Outer, path)
    assert "\n" not in str(info.value)
