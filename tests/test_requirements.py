"""The rule for tests that need what the repository does not hold (PostgreSQL, Redis, ``../shared`` data, a
browser): a skip on a developer's machine, a failure under CI's INSITU_REQUIRE_SERVICES=1."""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.conftest import shared_data


def test_missing_shared_data_skips_and_fails_under_the_ci_flag(tmp_path: Path, monkeypatch) -> None:
    missing = tmp_path / "ppe-hardhat-workwear"
    monkeypatch.delenv("INSITU_REQUIRE_SERVICES", raising=False)
    with pytest.raises(pytest.skip.Exception, match="ppe-hardhat-workwear"):
        shared_data(missing, "the shared PPE dataset")
    monkeypatch.setenv("INSITU_REQUIRE_SERVICES", "1")
    with pytest.raises(pytest.fail.Exception, match="INSITU_REQUIRE_SERVICES=1"):
        shared_data(missing, "the shared PPE dataset")
    missing.mkdir()
    assert shared_data(missing, "the shared PPE dataset") == missing
