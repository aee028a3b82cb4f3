"""Training: the LightningModule and the train entry point."""
