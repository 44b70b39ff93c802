"""The learned PPAD network, its losses and training loop (torch). Never imports `refine`."""
