"""The service's pilot display: a lidia display that cannot be reached is said to the
operator once, on the run and in the control room, and counted; the run goes on."""

from __future__ import annotations

from bench.service.auth import Principal
from bench.service.page import PageViews
from bench.session import free_loopback_port
from tests.service.conftest import LiveServer
from tests.service.test_api import SHORT, SUBJECT, wait_state


def test_an_unreachable_lidia_display_is_said_to_the_operator_and_counted(tmp_path):
    port = free_loopback_port()  # nobody listens: the kernel answers ICMP unreachable
    server = LiveServer(tmp_path, pilot_display=f"udp://127.0.0.1:{port}").start()
    try:
        op = server.client("operator")
        sid = op.post("/subjects", json=SUBJECT).json()["id"]
        run_id = op.post("/runs", json={"test": "bdft", "subject_id": sid, "task": "position",
                                        **SHORT}).json()["id"]
        run = wait_state(op, run_id, {"done", "aborted", "failed"})
        assert run["state"] == "done", run["reason"]  # the display is not in the safety chain
        said = run["progress"]["display_lost"]
        assert f"udp://127.0.0.1:{port}" in said and "refuses the datagrams" in said
        assert run["summary"]["display_lost_s"] > 1.0
        # the control room's run panel shows it
        panel = PageViews(server.manager, server.app.state.catalog).run(
            Principal("t", "viewer"))
        assert 'id="run-display-lost"' in panel and "refuses the datagrams" in panel
    finally:
        server.stop()
