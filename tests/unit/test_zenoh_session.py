"""Zenoh settings: multicast scouting always off, loopback endpoints, config tables and files."""

import json
from pathlib import Path

import pytest
import zenoh

from rov_hil.config import Section, parse_toml
from rov_hil.errors import ConfigError
from rov_hil.runtime.zenoh_session import (
    ZenohSettings,
    is_loopback_endpoint,
    loopback_endpoint,
)

ZENOH_CONFIGS = Path(__file__).resolve().parents[2] / "config" / "zenoh"


def get(cfg, key):
    return json.loads(cfg.get_json(key))


def section(text):
    return Section(parse_toml("test.toml", text), "", "test.toml").section("zenoh")


def test_defaults_are_a_loopback_peer_without_multicast():
    cfg = ZenohSettings().to_config()
    assert get(cfg, "mode") == "peer"
    assert get(cfg, "scouting/multicast/enabled") is False
    assert get(cfg, "listen/endpoints") == ["tcp/127.0.0.1:0"]  # never zenoh's own all-interfaces default
    assert get(cfg, "connect/endpoints") == []
    assert get(cfg, "connect/exit_on_failure") is False


def test_listener_and_connector_meet_on_one_port():
    hub = ZenohSettings.listener(7447).to_config()
    spoke = ZenohSettings.connector(7447, gossip_scouting=False).to_config()
    assert get(hub, "listen/endpoints") == ["tcp/127.0.0.1:7447"]
    assert get(spoke, "connect/endpoints") == ["tcp/127.0.0.1:7447"]
    assert get(spoke, "scouting/gossip/enabled") is False
    assert get(spoke, "scouting/multicast/enabled") is False


@pytest.mark.parametrize(("endpoint", "local"), [
    ("tcp/127.0.0.1:7447", True),
    ("tcp/127.9.9.9:1", True),
    ("tcp/[::1]:7447", True),
    ("tcp/localhost:7447", True),
    ("unixsock-stream//run/rov_hil.sock", True),
    ("tcp/0.0.0.0:7447", False),
    ("tcp/[::]:7447", False),
    ("tls/192.168.2.1:7447", False),
    ("tcp/router.example:7447", False),
])
def test_loopback_endpoints(endpoint, local):
    assert is_loopback_endpoint(endpoint) is local


def test_endpoints_leaving_the_host_are_refused_unless_allowed():
    with pytest.raises(ConfigError, match="leaves this host"):
        ZenohSettings(connect=("tls/192.168.2.1:7447",))
    ok = ZenohSettings(connect=("tls/192.168.2.1:7447",), loopback_only=False)
    assert get(ok.to_config(), "connect/endpoints") == ["tls/192.168.2.1:7447"]
    with pytest.raises(ConfigError, match="must look like"):
        ZenohSettings(listen=("127.0.0.1:7447",))
    assert loopback_endpoint(7, host="::1") == "tcp/[::1]:7"


def test_config_table():
    s = ZenohSettings.from_section(section(
        '[zenoh]\nlisten = ["tcp/127.0.0.1:7448"]\nconnect = []\ngossip_scouting = false\n'
        "multicast_scouting = false\n"
    ))
    assert s.listen == ("tcp/127.0.0.1:7448",) and s.connect == () and not s.gossip_scouting
    with pytest.raises(ConfigError, match="multicast_scouting"):
        ZenohSettings.from_section(section("[zenoh]\nmulticast_scouting = true\n"))
    with pytest.raises(ConfigError, match="unknown key"):
        ZenohSettings.from_section(section("[zenoh]\nmulticast = true\n"))
    with pytest.raises(ConfigError, match="zenoh.listen"):
        ZenohSettings.from_section(section('[zenoh]\nlisten = "tcp/127.0.0.1:1"\n'))
    with pytest.raises(ConfigError, match="mode"):
        ZenohSettings.from_section(section('[zenoh]\nmode = "broker"\n'))


def test_a_base_file_may_not_turn_multicast_on(tmp_path):
    f = tmp_path / "z.json5"
    f.write_text("""{ mode: "peer",
  scouting: { multicast: {
    enabled: true } } }""")  # a file that asks for multicast scouting
    with pytest.raises(ConfigError, match="multicast"):
        ZenohSettings(config_file=str(f)).to_config()
    f.write_text('{ listen: { endpoints: ["tcp/127.0.0.1:7450"] } }')
    cfg = ZenohSettings(config_file=str(f)).to_config()
    assert get(cfg, "listen/endpoints") == ["tcp/127.0.0.1:7450"]  # kept from the file
    assert get(cfg, "scouting/multicast/enabled") is False
    f.write_text("{ mode: ")
    with pytest.raises(ConfigError, match="z.json5"):
        ZenohSettings(config_file=str(f)).to_config()
    with pytest.raises(ConfigError, match="does not exist"):
        ZenohSettings(config_file=str(tmp_path / "missing.json5")).to_config()


@pytest.mark.parametrize("name", ["router.json5", "vehicle.json5", "topside.json5"])
def test_deployment_configs_parse_with_multicast_off(name):
    path = ZENOH_CONFIGS / name
    raw = zenoh.Config.from_file(str(path))
    assert get(raw, "scouting/multicast/enabled") is False
    with pytest.raises(ConfigError, match="leaves this host"):  # multi-host files need the opt-in
        ZenohSettings(config_file=str(path), mode=get(raw, "mode")).to_config()
    cfg = ZenohSettings(config_file=str(path), mode=get(raw, "mode"), loopback_only=False).to_config()
    assert get(cfg, "scouting/multicast/enabled") is False
    assert get(cfg, "scouting/gossip/enabled") == get(raw, "scouting/gossip/enabled")  # the file's choice
    assert get(cfg, "transport/link/tls/enable_mtls") is True
