"""``insitu sim kuka``: the simulated controller alone, holding an RSI session with a gateway elsewhere."""

from __future__ import annotations

from app.cli import main
from workers.gateway.kuka import GatewayConfig, KukaRsiGateway


def test_the_simulated_controller_talks_rsi_to_the_gateway_it_is_pointed_at(capsys):
    gateway = KukaRsiGateway(GatewayConfig()).start()
    try:
        host, port = gateway.address
        code = main(["sim", "kuka", "--rsi-host", host, "--rsi-port", str(port), "--time-scale", "4", "--seconds", "1"])
        assert code == 0
        assert gateway.cycles > 0  # how many fit in the wall second depends on the host's load, not the code
        state = gateway.robot_state()
        assert state is not None and state.digital_outputs.get(1) is False
        assert f"sending RSI to {host}:{port}" in capsys.readouterr().out
    finally:
        gateway.close()


def test_bad_simulation_settings_exit_2(capsys):
    assert main(["sim", "kuka", "--rsi-port", "49152", "--cycle-ms", "5", "--seconds", "0"]) == 2
    assert "4 or 12 ms" in capsys.readouterr().err
