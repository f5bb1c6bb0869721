"""Reference controllers of the trocar family (Krupa et al.): depth estimators and the Eq. 5 hybrid force/motion policies."""
