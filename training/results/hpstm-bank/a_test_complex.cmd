ESFP_HPSTM_BATCH=32 ESFP_HPSTM_MODEL=hpstm-bodies.onnx esfp eval --split test --profile complex --methods clean,noisy,savgol,one-euro,kalman-rts,hpstm,hpstm-k2 --threads 2 --json a_test_complex.json
