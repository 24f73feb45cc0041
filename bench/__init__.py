"""The top of the house: the service, the `bench` command, sessions and reports.

`bench.service` is the REST API, the catalog, tokens, the run manager and the control-room
page; `bench.cli` the command line; `bench.session` where a run meets a rig (simulated or
real); `bench.report` the HTML report. The science leaf is the top-level package `analysis`.
"""

