"""The task stack as prioritized or weighted QPs with box joint limits (SPEC section 3)."""

from qpcom.methods.qp.formulations import FORMULATIONS, make_qp_solver, qp_step

__all__ = ["FORMULATIONS", "make_qp_solver", "qp_step"]
