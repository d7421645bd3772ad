"""Training an affordance model on one fold: the run (:mod:`~vtmodels.training.train`), what it
is asked (:mod:`~vtmodels.training.train_config`), the loop (:mod:`~vtmodels.training.train_loop`),
its resumable state (:mod:`~vtmodels.training.train_state`) and the named recipes
(:mod:`~vtmodels.training.recipes`, plain data without torch, so that ``vt train --help`` stays
fast: this file imports nothing).
"""
