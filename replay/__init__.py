"""Reading and analysing logged runs (MCAP). Never touches a live link."""
