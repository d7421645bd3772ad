"""The affordance networks (paper section III-A): the AGN (:mod:`~vtmodels.nets.agn`), the
comparison model (:mod:`~vtmodels.nets.baseline`), their blocks, keypoints, the support pathway
(:mod:`~vtmodels.nets.mass_belief`) and the loss terms they share (:mod:`~vtmodels.nets.map_loss`).

They import nothing else of :mod:`vtmodels`; :mod:`vtmodels.registry` names them.
"""
