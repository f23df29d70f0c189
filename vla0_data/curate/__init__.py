"""Curation: find idle frames, frozen cameras, clock problems, flat dimensions and missing task
text (``vla0-data doctor``), and leave frames out of a conversion (``[filter]``).

The detectors (``idle``, ``frozen``, ``clock``, ``dims``, ``tasks``) are pure numpy functions;
``measure`` reads what they need from a recording, ``filter`` applies a ``[filter]`` section to
an episode, ``doctor`` runs them all into a :class:`~vla0_data.curate.report.DoctorReport`.
"""
