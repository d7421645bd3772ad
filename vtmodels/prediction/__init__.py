"""A trained model's maps: episode scores (:mod:`~vtmodels.prediction.predict`), one map for one
image and its explorations file (``vt predict``: :mod:`~vtmodels.prediction.predict_map`,
:mod:`~vtmodels.prediction.explorations`) and the heat-map pictures
(:mod:`~vtmodels.prediction.overlay`).
"""
