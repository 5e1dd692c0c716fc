ESFP_HPSTM_BATCH=32 ESFP_HPSTM_MODEL=hpstm.onnx esfp eval --demo --profile complex --methods clean,noisy,savgol,one-euro,kalman-rts,hpstm,hpstm-uniform,hpstm-k2 --threads 2 --json b_demo_complex.json
