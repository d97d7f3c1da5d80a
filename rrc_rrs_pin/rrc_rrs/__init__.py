"""The 2-RRC/1-RRS parallel manipulator, built on the generic closed-loop layer.

Its parameters and URDF generator, its model (tree + closures), the
closed-form legs, inverse and forward kinematics in all 8 working modes,
singularity indicators, closure reactions, driving torques and generalized
inertia, reduced (platform) coordinates, trajectories, the run config, the
paper's tables and the example pipeline. The closed form is the fast
specialisation behind the generic interfaces of ``rrc_rrs_pin.closedloop``.
"""
