"""The paper's four conditions, a 2x2 of its two assistance methods, named once for everyone.

``baseline``: neither; ``va``: the virtual admittance (the APF pull while the operator drives);
``mmipn``: the grasp planned from MMIPN's estimate; ``mirage``: both. Light on purpose: the
command line's parser reads it without loading Drake.
"""

__all__ = ["CONDITIONS", "VA_CONDITIONS", "MMIPN_CONDITIONS"]

CONDITIONS = ("baseline", "va", "mmipn", "mirage")
VA_CONDITIONS = ("va", "mirage")  # The admittance is on.
MMIPN_CONDITIONS = ("mmipn", "mirage")  # The grasp is planned from MMIPN's estimate.
