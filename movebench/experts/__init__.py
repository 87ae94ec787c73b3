"""Experts: the full-state oracle, its grasp geometry, and the demonstrations it records (SPEC §6, §7).

=====================  ==========================================================
module                 holds
=====================  ==========================================================
``grasp``              grasp heights, jaw yaw error, step clipping (no simulator)
``oracle``             the full-state intercept-descend-close-lift oracle
``demonstrations``     ``movebench demos``: resumable, sharded oracle demonstrations
=====================  ==========================================================
"""
