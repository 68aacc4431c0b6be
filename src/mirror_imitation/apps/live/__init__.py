"""The live mode: agents on a blackboard, run by a wall or a simulated clock, and a browser dashboard.

Modules, one concept each: :mod:`.blackboard` (named, timestamped values),
:mod:`.topics` (the table of names and the wiring check),
:mod:`.clock` (agents and the two runners), :mod:`.messages` (what agents
write), :mod:`.agents` (body, camera, perception, association, babbling,
twin driver), :mod:`.render` (rendering in a child process),
:mod:`.sources` (video and webcam), :mod:`.game` (the imitation game), :mod:`.session` (one live run),
:mod:`.outcome` (what it produced), :mod:`.server` (the dashboard) and
:mod:`.app` (the ``live`` command's results folder).
"""
