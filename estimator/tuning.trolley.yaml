# Tuning for the trolley set-up (the study's third): wheels give a non-holonomic constraint, no vertical motion.
nhc:
  enabled: true          # no sideways or vertical velocity in the body frame
  sigma_m_s: 0.03
  rate_hz: 20.0
zupt_vertical:
  sigma_m_s: 0.02        # the floor is flat: the vertical velocity really is zero
