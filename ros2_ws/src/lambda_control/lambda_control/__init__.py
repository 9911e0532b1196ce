"""ROS-free control of the lambda robot on the reduced model.

``paths``: end-effector paths; ``inversion``: feedforward by stable inversion (two-point BVP of
the internal dynamics); ``control_laws``: r-nlc, nlc, pd, r-nlc-lqr; ``gain_design``: LQR-based
gains and the sampled closed loop's stability; ``reference``: time-indexed reference samples;
``metrics``: tracking metrics of a run; ``closed_loop``: the offline closed loop.
"""
