"""fivebar_pin: dynamic output-mode switching of closed-chain mechanisms."""
