"""The numpy-only core: the iCub's joints and ranges, arm kinematics, the associative memory and its rules.

Nothing here imports the simulator, the encoders or the experiment.
"""
