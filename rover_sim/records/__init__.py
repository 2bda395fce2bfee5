"""The records of a run: what is written for people and tools to read afterwards.

`schemas` (MCAP topics and JSON Schemas), `recorder` (the MCAP writer, an episode
callback), `report` (reads a log back), `render` and `video` (MuJoCo frames through
EGL or OSMesa, H.264), `film` (a run's frames into its video and log) and `overlay` (the
video's labels), `figures`, `tables`, `paired` (the paired tests and their correction) and
`campaign_report`, `layout` (a Foxglove layout
for the log) and `viewer` (MuJoCo's live window on a run). Records hang on the episode
loop as callbacks and never change what it computes.
"""
