"""The acrobot model: parameters, dynamics (eqs. 1-11), gravity load (eq. 4, Fig 5) and the
transformed state space (eqs. 12-17)."""
