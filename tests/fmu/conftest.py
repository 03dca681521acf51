"""The FMUs, built once per test session (their binaries come from the compile cache after the first build)."""
import pytest

from dynamics import compiled


@pytest.fixture(scope="session")
def bridge_fmu(tmp_path_factory):
    """tmm3m_bridge.fmu in a scratch folder; the tests skip without fmpy or a C compiler."""
    pytest.importorskip("fmpy")
    if not compiled.available():
        pytest.skip("the FMU's binary needs a C compiler")
    from fmu import build_bridge

    return build_bridge(tmp_path_factory.mktemp("fmu"))
