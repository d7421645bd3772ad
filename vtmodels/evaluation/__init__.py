"""Cross-validated evaluation and the leaderboard (paper section IV-B): ``vt eval``
(:mod:`~vtmodels.evaluation.evaluate`, :mod:`~vtmodels.evaluation.eval_config`,
:mod:`~vtmodels.evaluation.eval_jobs`), ``vt score`` (:mod:`~vtmodels.evaluation.scoring`), the
reference scorers beside every table (:mod:`~vtmodels.evaluation.reference`,
:mod:`~vtmodels.evaluation.support_rule`), the leaderboard (:mod:`~vtmodels.evaluation.leaderboard`)
and its ROC pictures (:mod:`~vtmodels.evaluation.roc`).
"""
