"""The one rig simulator: a module per sensor (dmu11, rovins, pps, camera...) and the log/trajectory synthesis."""
