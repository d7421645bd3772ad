"""The motion-planning loop (paper section III-B): the location classifier, the exploration
environment, logged transitions, the offline DQN and the success rates of the six frameworks.

It uses the affordance models of :mod:`vtmodels` (their checkpoints and maps); nothing outside
this package and the CLI imports it.
"""
