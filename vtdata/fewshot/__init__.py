"""What a learner reads from a dataset file: few-shot episodes (:mod:`~vtdata.fewshot.episodes`,
paper section III-A), a fold's fixed evaluation episodes as a file
(:mod:`~vtdata.fewshot.episode_list`), the flips and turns of an episode
(:mod:`~vtdata.fewshot.flips`) and the samples' touch vectors (:mod:`~vtdata.fewshot.touch`).
"""
