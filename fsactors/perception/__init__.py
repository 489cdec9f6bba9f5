"""fsactors.perception: the vision pipeline's pure cores (no Ray).

Detector (``model``, ``train``, ``synthetic``, ``evaluate``, ``hpsearch``, ``backends``,
``centernet``, ``yolo``), IOU tracker (``iou_tracker``) and pinhole positioning (``positioning``).
Torch is imported only by ``model``, ``train``, ``export`` and the torch backend.
"""

CLASS_NAMES = ("blue", "yellow", "orange", "large_orange", "unknown")  # index = ConeColor
