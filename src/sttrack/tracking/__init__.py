"""Online trackers (``kf``, ``state-head``, ``stt``) on one shared framework (:mod:`.base`)."""
