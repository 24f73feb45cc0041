"""Prediction documents written before predictions were rows of the catalog are filed at start,
under new ids; one whose runs are gone stays where it is, unfiled."""

from __future__ import annotations

import json
from types import SimpleNamespace

from bench.catalog import Catalog
from bench.service.predictions import PredictionStore


def test_documents_of_before_are_filed_once_with_their_old_id(tmp_path, database_url):
    catalog = Catalog(database_url)
    subject = catalog.add_subject(code="P01", sex="female", age_years=26.0, mass_kg=53.0,
                                  height_m=1.72, notes="")
    bdft, fdft = (catalog.add_run(test, subject.id, {}) for test in ("bdft", "fdft"))
    folder = tmp_path / "predictions"
    folder.mkdir()
    old = {"id": 3, "h_bdft": {"estimator": "prediction"},
           "inputs": {"h_bdft": {"run": bdft.id}, "h_fdft": {"run": fdft.id},
                      "compare": None, "by": "tok3"}}
    (folder / "3.prediction.json").write_text(json.dumps(old))
    orphan = {**old, "id": 4, "inputs": {**old["inputs"], "h_bdft": {"run": 999}}}
    (folder / "4.prediction.json").write_text(json.dumps(orphan))
    store = PredictionStore(folder, SimpleNamespace(catalog=catalog))
    (row,) = catalog.predictions()
    assert (row.bdft_run, row.fdft_run, row.token_id) == (bdft.id, fdft.id, "tok3")
    doc = store.get(row.id)
    assert doc["former_id"] == 3 and doc["id"] == row.id
    assert doc["h_bdft"] == {"estimator": "prediction"}
    assert (folder / "4.prediction.json").exists()  # its runs are gone: left as it was
    assert [a.action for a in catalog.audit()] == ["prediction_made"]
    PredictionStore(folder, SimpleNamespace(catalog=catalog))  # again: nothing more to file
    assert len(catalog.predictions()) == 1
