"""The run of one case: the time loop (``loop``) and the coupled time step of fluid, immersed
boundaries, interactions and rigid bodies (``suspension``)."""
