"""Campaign files: validation with one-line errors naming the key; the pipeline on real and synthetic data."""
import json
import math
from pathlib import Path

import numpy as np
import pytest

from headcheck import campaign, cli
from headcheck.errors import HeadcheckError, InputError

GOOD = """
title = "T"
units = "arcmin"
variant = 2
[reference]
sigma_ref = 0.6
eps_ref = 0.05
[norm]
sigma_max = 2.0
[[runs]]
name = "A"
tested = "a.csv"
reference = {path = "r.nmea", format = "nmea"}
"""


def _write(tmp_path, text, name="c.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_good_campaign_is_read(tmp_path):
    cfg = campaign.load_campaign(_write(tmp_path, GOOD))
    assert cfg.units == "arcmin" and cfg.variant == 2 and cfg.sigma_max == 2.0
    assert cfg.reference.var_sigma_ref2 == pytest.approx(4 * 0.05**2 * 0.6**4)
    r = cfg.runs[0]
    assert r.tested.path == tmp_path / "a.csv" and r.reference.format == "nmea"


@pytest.mark.parametrize("change, fragment", [
    (("variant = 2", "variant = 4"), "'variant' must be 1, 2 or 3"),
    (("units = \"arcmin\"", "units = \"furlong\""), "'units' must be one of"),
    (("eps_ref = 0.05", "eps_ref = 0.05\nfoo = 1"), "unknown key 'reference.foo'"),
    (("title = \"T\"", "title = \"T\"\ncolour = 3"), "unknown key 'colour'"),
    (("sigma_max = 2.0", "sigma_max = -2.0"), "'norm.sigma_max' must be positive"),
    (("sigma_max = 2.0", "sigma_max = \"two\""), "'norm.sigma_max' must be a number"),
    (("eps_ref = 0.05", "eps_ref = 0.05\nn_cal = 100"), "exactly one of"),
    (("tested = \"a.csv\"", ""), "'runs[0].tested' is missing"),
    (("format = \"nmea\"", "format = \"nmea\", colour = 1"), "unknown key 'runs[0].reference.colour'"),
    (("variant = 2", "variant = 2\n[align]\noffset = \"sometimes\""), "offset must be auto, none"),
])
def test_bad_campaign_names_the_key(tmp_path, change, fragment):
    p = _write(tmp_path, GOOD.replace(*change))
    with pytest.raises(InputError) as e:
        campaign.load_campaign(p)
    msg = str(e.value)
    assert fragment in msg and str(p) in msg and "\n" not in msg


def test_bad_toml_and_missing_file(tmp_path, capsys):
    p = _write(tmp_path, "units = ")
    with pytest.raises(InputError, match="not valid TOML"):
        campaign.load_campaign(p)
    code = cli.main(["analyze", str(tmp_path / "nope.toml")])
    err = capsys.readouterr().err
    assert code == 2 and "no such campaign file" in err and err.count("\n") == 1


def test_cli_units_must_agree_with_the_file(tmp_path):
    cfg = campaign.load_campaign(_write(tmp_path, GOOD))
    with pytest.raises(HeadcheckError, match="differs from the campaign file"):
        campaign.override(cfg, units="deg")
    assert campaign.override(cfg, variant=3).variant == 3
