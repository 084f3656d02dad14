"""The user's files (configs, CSV paths, replays, motion files, netem traces) and the shared
``--connect`` option: every bad input is one line naming file (line, column) or option and
value, never a traceback (issue 12, finding 10)."""

from __future__ import annotations

import sys
from collections.abc import Callable
from pathlib import Path

import pytest
from typer.testing import CliRunner

from netem.delay import read_delay_trace, read_table_file
from netem.profiles import load_file
from netem.rate import read_mahimahi
from operator_daemon import cli as operator_cli
from operator_daemon.devices import ReplayDevice
from operator_daemon.patterns import CsvPath
from remote_daemon import cli as remote_cli
from remote_daemon.scene import MotionFile
from shared.cli import check_hosts_resolve, endpoint_host, zenoh_overrides
from shared.config import read_toml
from shared.errors import ConfigError, ProfileError, SceneError, TeleopError
from shared.files import read_text
from shared.router import router_config

NOT_UTF8 = b"\xff\xfe garbage \x80\n"
UNRESOLVABLE = "tcp/no-such-host.invalid:7447"  # .invalid never resolves (RFC 6761)

Loader = Callable[[Path], object]

LOADERS: list[tuple[str, Loader, type[TeleopError], bytes]] = [
    ("config", read_toml, ConfigError, b'session = "a"\n'),
    ("csv path", CsvPath.load, ConfigError, b"t_s,x_m,y_m,z_m\n0,0.4,0,0.2\n"),
    (
        "replay",
        ReplayDevice.load,
        ConfigError,
        b"t_ns,x_m,y_m,z_m,qx,qy,qz,qw,vx_m_s,vy_m_s,vz_m_s,buttons,engaged\n",
    ),
    ("motion", MotionFile, SceneError, b"t_s,x_m,y_m,z_m,qx,qy,qz,qw\n0,0,0,0,0,0,0,1\n"),
    ("delay trace", read_delay_trace, ProfileError, b"time_ms,delay_ms\n0,5\n"),
    ("delay table", read_table_file, ProfileError, b"1 2 3\n"),
    ("mahimahi", read_mahimahi, ProfileError, b"1\n2\n"),
    ("netem profile", load_file, ProfileError, b'description = "x"\n'),
]
IDS = [name for name, *_ in LOADERS]


@pytest.mark.parametrize(("name", "load", "error", "good_head"), LOADERS, ids=IDS)
def test_non_utf8_file_is_one_error_naming_file_and_line(
    tmp_path: Path, name: str, load: Loader, error: type[TeleopError], good_head: bytes
) -> None:
    path = tmp_path / "bad.txt"
    path.write_bytes(good_head + NOT_UTF8)
    line = good_head.count(b"\n") + 1
    with pytest.raises(error) as err:
        load(path)
    msg = str(err.value)
    assert str(path) in msg and f"line {line}: not UTF-8 text (byte 0xff)" in msg
    assert "\n" not in msg


@pytest.mark.parametrize(("name", "load", "error", "good_head"), LOADERS, ids=IDS)
def test_a_directory_is_one_error_naming_it(
    tmp_path: Path, name: str, load: Loader, error: type[TeleopError], good_head: bytes
) -> None:
    with pytest.raises(error) as err:
        load(tmp_path)
    assert str(tmp_path) in str(err.value) and "Is a directory" in str(err.value)


def test_read_text_drops_a_bom_and_names_missing_files(tmp_path: Path) -> None:
    path = tmp_path / "a.csv"
    path.write_bytes(b"\xef\xbb\xbfx\n")
    assert read_text(path, "CSV path", ConfigError) == "x\n"
    with pytest.raises(ConfigError, match=r"CSV path '.*nope.csv' cannot be read: No such file"):
        read_text(tmp_path / "nope.csv", "CSV path", ConfigError)


# ------------------------------------------------------------- implausible positions

BAD_POSITIONS = ["1e300", "nan", "inf", "-inf", "10.5", "-1e6"]


@pytest.mark.parametrize("value", BAD_POSITIONS)
def test_csv_path_rejects_implausible_positions_naming_line_and_column(
    tmp_path: Path, value: str
) -> None:
    path = tmp_path / "p.csv"
    path.write_text(f"t_s,x_m,y_m,z_m\n0,0.4,0.0,0.2\n1,0.4,{value},0.2\n")
    with pytest.raises(ConfigError) as err:
        CsvPath.load(path)
    assert f"CSV path {str(path)!r} line 3 column y_m" in str(err.value)
    assert "plausible position" in str(err.value)


def test_csv_path_names_the_column_of_a_non_number_and_keeps_good_files(tmp_path: Path) -> None:
    path = tmp_path / "p.csv"
    path.write_text("t_s,x_m,y_m,z_m,engage\n0,0.4,0.0,0.2,1\n1,0.4,0.1,-9.9,0\n")
    p = CsvPath.load(path)
    assert p.rows[-1] == (1.0, 0.4, 0.1, -9.9, False)
    path.write_text("t_s,x_m,y_m,z_m,engage\n0,0.4,abc,0.2,1\n")
    with pytest.raises(ConfigError, match=r"line 2 column y_m: 'abc' is not a number"):
        CsvPath.load(path)
    path.write_text("t_s,x_m,y_m,z_m,engage\n0,0.4,0,0.2,inf\n")
    with pytest.raises(ConfigError, match=r"line 2 column engage: 'inf' is not 0 or 1"):
        CsvPath.load(path)


def test_replay_rejects_implausible_positions(tmp_path: Path) -> None:
    path = tmp_path / "r.csv"
    head = "t_ns,x_m,y_m,z_m,qx,qy,qz,qw,vx_m_s,vy_m_s,vz_m_s,buttons,engaged\n"
    path.write_text(head + "0,0.4,0,0.2,0,0,0,1,0,0,0,0,1\n" + "1,1e300,0,0.2,0,0,0,1,0,0,0,0,1\n")
    with pytest.raises(ConfigError, match=r"replay file '.*r.csv' line 3 column x_m: 1e\+300"):
        ReplayDevice.load(path)


def test_motion_file_rejects_implausible_positions_and_zero_quaternions(tmp_path: Path) -> None:
    path = tmp_path / "m.csv"
    path.write_text("t_s,x_m,y_m,z_m,qx,qy,qz,qw\n0,0,0,0,0,0,0,1\n1,0,0,20,0,0,0,1\n")
    with pytest.raises(SceneError, match=r"motion file '.*m.csv' line 3 column z_m: 20.0"):
        MotionFile(path)
    path.write_text("t_s,x_m,y_m,z_m,qx,qy,qz,qw\n0,0,0,0,0,0,0,1\n1,0,0,0,0,0,0,0\n")
    with pytest.raises(SceneError, match=r"m.csv:3: the quaternion is zero"):
        MotionFile(path)


# ------------------------------------------------------------- --connect and --config


def test_endpoint_host_parsing() -> None:
    assert endpoint_host("tcp/10.0.0.2:7447") == "10.0.0.2"
    assert endpoint_host("udp/[::1]:7448") == "::1"
    assert endpoint_host("tcp/robot.lab:7447#iface=eth0") == "robot.lab"
    assert endpoint_host("unixsock-stream//tmp/z.sock") is None
    assert endpoint_host("nonsense") is None


def test_unresolvable_connect_host_is_a_config_error_naming_option_and_value() -> None:
    with pytest.raises(ConfigError) as err:
        zenoh_overrides(connect=["tcp/127.0.0.1:7447", UNRESOLVABLE])
    assert str(err.value).startswith(f"--connect {UNRESOLVABLE!r}: host 'no-such-host.invalid'")
    check_hosts_resolve(["tcp/localhost:7447", "udp/[::1]:7448", "tcp/127.0.0.1:1"], "--connect")
    with pytest.raises(ConfigError, match="--connect"):
        router_config(["tcp/127.0.0.1:0"], [UNRESOLVABLE])


@pytest.mark.parametrize("main", [operator_cli.main, remote_cli.main], ids=["operator", "remote"])
def test_daemon_with_unresolvable_connect_fails_at_start_with_one_line(
    main: Callable[[], None], monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    argv = ["teleop", "run", "--connect", UNRESOLVABLE, "--duration-s", "0.2", "--viz", "none"]
    monkeypatch.setattr(sys, "argv", argv)
    with pytest.raises(SystemExit) as exc:
        main()
    assert exc.value.code == 1
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"ConfigError: --connect {UNRESOLVABLE!r}: host") and "\n" not in err


@pytest.mark.parametrize("app", [operator_cli.app, remote_cli.app], ids=["operator", "remote"])
def test_config_pointing_at_a_directory_or_non_utf8_is_one_line(
    app: object, tmp_path: Path
) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_bytes(NOT_UTF8)
    for path, why in ((tmp_path, "cannot be read: Is a directory"), (bad, "not UTF-8 text")):
        res = CliRunner().invoke(app, ["run", "--config", str(path)])  # type: ignore[arg-type]
        assert res.exit_code == 1 and not isinstance(res.exception, (OSError, ValueError))
        assert res.output.strip().startswith(f"ConfigError: config file {str(path)!r}")
        assert why in res.output and len(res.output.strip().splitlines()) == 1
