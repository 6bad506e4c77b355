"""The page's CSV and npz downloads hold exactly the arrays and columns `blindgrasp run` writes
(issue 33): both sets are read from the files each made, never typed here."""

import io

import numpy as np

from blindgrasp.app.tools.viser_client import ViserTestClient, wait_until


def downloaded(client: ViserTestClient) -> tuple[str, bytes]:
    start, got = client.wait_for_download(timeout=120)
    assert start is not None and len(got) >= start["part_count"], "the download never completed"
    return start["filename"], b"".join(bytes(m["content"]) for m in sorted(got, key=lambda m: m["part_index"]))


def test_the_page_exports_have_the_runs_names(app, tmp_path):
    from blindgrasp.app.cli import main

    out = tmp_path / "run"
    assert main(["run", "--scenario", "hold", "--duration", "0.05", "--out", str(out), "--no-figures"]) == 0
    with np.load(out / "trajectory.npz") as npz:
        run_arrays = {k: npz[k].shape[1:] for k in npz.files}
    run_columns = (out / "trajectory.csv").read_text().splitlines()[0].split(",")

    loop = app.loop
    assert wait_until(lambda: len(loop.view.recording) > 20)
    clients = [ViserTestClient(app.server.get_port()) for _ in range(2)]
    try:
        for client, label in zip(clients, ("Download npz", "Download CSV"), strict=True):
            client.click(client.gui_uuid(label))
        (npz_name, npz_bytes), (csv_name, csv_bytes) = (downloaded(c) for c in clients)
    finally:
        for client in clients:
            client.close()
    assert npz_name.endswith(".npz") and csv_name.endswith(".csv")
    with np.load(io.BytesIO(npz_bytes)) as npz:
        page_arrays = {k: npz[k].shape[1:] for k in npz.files}
        rows = len(npz["t"])
        roll = npz["roll"]
    assert page_arrays == run_arrays  # the same names, each of the same per-sample shape
    page_columns = csv_bytes.decode().splitlines()[0].split(",")
    assert page_columns == run_columns  # the same columns, in the same order
    assert rows > 20 and len(csv_bytes.decode().splitlines()) > 20  # (each the history at its own click)
    assert np.all(np.isfinite(roll)) and np.abs(roll).max() < 0.01  # m: each contact's move over its face
