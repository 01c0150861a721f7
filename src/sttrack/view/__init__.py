"""``sttrack view``: replays of tracks for people — a self-contained HTML page and an MCAP file.

:func:`~sttrack.view.scene.build_scene` cuts a segment to a frame range with its labels,
detections, each tracker's tracks and their evaluation events (id switches, false positives and
misses at MOTA's best cutoff, :mod:`sttrack.view.events`). :func:`~sttrack.view.html.render_html`
writes it as one HTML file and :func:`~sttrack.view.mcap_writer.write_mcap` as Foxglove messages.
:func:`~sttrack.view.run.write_views` does both for the segments of a dataset folder.
"""
