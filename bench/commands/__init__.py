"""Sub-commands of ``bench`` that stand on several parts of the service (``bench catalog``,
``bench study``); :mod:`bench.cli` adds them."""
