"""Recording a room's traffic and playing it back: ``roomsense record`` and ``roomsense replay``.

=====================  =====================================================================
module                 what
=====================  =====================================================================
:mod:`.recorder`       :class:`~.recorder.Recorder`: every sample and token of a room to a file
:mod:`.replayer`       :class:`~.replayer.Replayer`: a recording back on the bus, paced, retargeted
:mod:`.retime`         a recorded message made live: time, seq, HLC and room rewritten
:mod:`.files`          recording files on disk (the format is :mod:`roomsense.protocol.recording`)
:mod:`.errors`         ``RecordingFileError``, ``ReplayRefused``
=====================  =====================================================================
"""
