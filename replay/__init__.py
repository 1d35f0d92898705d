"""Run logs (MCAP): their format, and the analysis of logged runs. Never touches a live link.

* ``logformat/``: the run-log format, one spec per topic (topics, writer, reader, chunks, docs);
* ``geojson``: the plan drawn as GeoJSON (the log's map layer and ``mission export``);
* ``jsonsafe``: JSON numbers that cannot overflow (also behind mission/jsonio.py);
* ``trajectory``, ``weeds``, ``analysis``, ``report``: measuring a logged run and reporting it.
"""
