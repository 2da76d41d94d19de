"""Statistics of the contact forces: the F_n* statistics gathered during a run
(``contact_statistics``) and the confidence intervals of correlated series (``uncertainty``)."""
