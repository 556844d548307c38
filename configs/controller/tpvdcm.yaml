# controller=tpvdcm: the two-point visual driver control model with Table I of the paper.
# Every default (Table I included) lives once, in twopoint.control.controllers.TpvdcmControllerConfig
# and twopoint.control.tpvdcm.TpvdcmParams; override e.g. controller.model.K_a=25.
defaults:
  - tpvdcm_schema
