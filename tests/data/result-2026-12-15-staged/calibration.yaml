format: fgcal-result/1
method: staged
setup: eye-to-hand
converged: true
status: converged
message: 'POE least squares: converged after 5 iterations'
transforms:
  T_base_cam:
    matrix:
    - [-0.0017690875855932956, -0.2439650719215493, 0.9697824054969383, -1.636782437351934]
    - [-0.9999200053279074, 0.012577259727636339, 0.001339956260962414, -0.10707730392634987]
    - [-0.012524107718804287, -0.9697024575714226, -0.2439678062896638, 0.42170927609924846]
    - [0.0, 0.0, 0.0, 1.0]
  T_tool_target:
    matrix:
    - [0.9999981024916159, 0.001138069996391818, -0.001581078698613518, 0.0007804776852940413]
    - [-0.001143775523943251, 0.9999928210577617, -0.003612424461580205, 0.00011014344694612924]
    - [0.0015769561562469518, 0.003614226006091367, 0.999992225259606, 0.07968086056261646]
    - [0.0, 0.0, 0.0, 1.0]
marker_map:
  type: marker-map
  dictionary: DICT_4X4_50
  marker_length: 0.05
  reference_marker: 0
  markers:
    0:
      xyz: [0.0, 0.0, 0.0]
      quat_wxyz: [1.0, 0.0, 0.0, 0.0]
    1:
      xyz: [0.05173278783798164, 0.00025282434821755805, -0.021556994043092546]
      quat_wxyz: [0.652118797089933, 0.2726173258301168, 0.2722353348822269, 0.652923265461399]
    2:
      xyz: [-0.00014215939184928568, 0.051227714914577865, -0.020658092342518062]
      quat_wxyz: [0.0007805701767207214, -0.0010591459152959795, -0.3851734855124197, -0.9228432450738008]
    3:
      xyz: [-0.0517346012464291, 0.0001788256645216288, -0.021179530329170682]
      quat_wxyz: [0.6541835074351157, 0.2661726990629728, -0.27208222054748094, -0.6535803685357862]
    4:
      xyz: [-2.645448892192982e-05, -0.05152456577475244, -0.02114916750642556]
      quat_wxyz: [0.9256930107560569, 0.3782653308151257, 0.002113218040986479, -0.001823088100254283]
    5:
      xyz: [0.07263006840509233, 3.9380719593750464e-05, -0.07226125391061489]
      quat_wxyz: [0.49981671106837766, 0.5051055561766075, 0.49893031507639574, 0.496105002145794]
    6:
      xyz: [0.051945023049630466, 0.0508549025654283, -0.07242902745497105]
      quat_wxyz: [0.2676593429033674, 0.26826142531265007, 0.6563571664643825, 0.6523722510013819]
    7:
      xyz: [0.00020956179276353825, 0.07270306623209473, -0.07272757384579458]
      quat_wxyz: [0.0022417376922626705, 0.0050055974250266975, -0.7088288966934237, -0.7053591381834656]
    8:
      xyz: [-0.05071299204626128, 0.050586751828416376, -0.0728024658250765]
      quat_wxyz: [0.2712336939541577, 0.2741669331281496, -0.6551648476163631, -0.6496335878715899]
    9:
      xyz: [-0.072426406871, 0.0, -0.072426406871]
      quat_wxyz: [0.5, 0.5, -0.5, -0.5]
    10:
      xyz: [-0.052199594465940496, -0.05239502367044396, -0.07113060172822781]
      quat_wxyz: [0.6587196604255321, 0.6488611003563601, -0.26819940908683493, -0.2704380860357465]
    11:
      xyz: [-0.0007821300155957575, -0.07414696272460218, -0.07091149514721809]
      quat_wxyz: [0.7121223840769644, 0.7020136530217665, 0.006418802021807358, -0.004164138347847543]
    12:
      xyz: [0.04858451575328204, -0.042685276788112875, -0.0802792265004049]
      quat_wxyz: [0.6590347678947861, 0.6471362280601679, 0.2746868515994775, 0.26727328822067203]
camera:
  width: 1280
  height: 720
  fx: 950.0
  fy: 950.0
  cx: 640.0
  cy: 360.0
  dist: [0.0497, -0.1873, 0.0005, -0.0003, -0.0026]
parameters:
- name: shoulder_pan.wx
  value: 0.001888789375505982
  sigma: .nan
- name: shoulder_pan.wy
  value: -0.0025123675907615297
  sigma: .nan
- name: shoulder_pan.wz
  value: 0.9994669376968501
  sigma: .nan
- name: shoulder_pan.vx
  value: 0.0012017814516103117
  sigma: .nan
- name: shoulder_pan.vy
  value: -0.004073043834021844
  sigma: .nan
- name: shoulder_pan.vz
  value: -0.00545861721015348
  sigma: .nan
- name: shoulder_lift.wx
  value: -0.0009008111461594419
  sigma: .nan
- name: shoulder_lift.wy
  value: -0.9850614987369214
  sigma: .nan
- name: shoulder_lift.wz
  value: -0.02135128327650255
  sigma: .nan
- name: shoulder_lift.vx
  value: 0.07762421242092324
  sigma: .nan
- name: shoulder_lift.vy
  value: -0.007788324587019043
  sigma: .nan
- name: shoulder_lift.vz
  value: -0.007246886124483428
  sigma: .nan
- name: elbow.wx
  value: -0.013582339981030832
  sigma: .nan
- name: elbow.wy
  value: -0.9788628820503695
  sigma: .nan
- name: elbow.wz
  value: -0.016367230711655193
  sigma: .nan
- name: elbow.vx
  value: 0.09757106694919228
  sigma: .nan
- name: elbow.vy
  value: -0.013009759689596131
  sigma: .nan
- name: elbow.vz
  value: 0.4231154265252852
  sigma: .nan
- name: wrist_1.wx
  value: -0.005974680295788431
  sigma: .nan
- name: wrist_1.wy
  value: -0.9986953147497306
  sigma: .nan
- name: wrist_1.wz
  value: -0.009218901348791435
  sigma: .nan
- name: wrist_1.vx
  value: 0.09144649815332942
  sigma: .nan
- name: wrist_1.vy
  value: -0.008622150010358461
  sigma: .nan
- name: wrist_1.vz
  value: 0.8391919111678054
  sigma: .nan
- name: wrist_2.wx
  value: 0.014047042314725764
  sigma: .nan
- name: wrist_2.wy
  value: 0.013074130898200791
  sigma: .nan
- name: wrist_2.wz
  value: -1.0080083655879652
  sigma: .nan
- name: wrist_2.vx
  value: 0.09495633622243005
  sigma: .nan
- name: wrist_2.vy
  value: -0.8494418523731454
  sigma: .nan
- name: wrist_2.vz
  value: -0.006322884378593365
  sigma: .nan
- name: wrist_3.wx
  value: 0.0043087562691003145
  sigma: .nan
- name: wrist_3.wy
  value: -1.0020018634128682
  sigma: .nan
- name: wrist_3.wz
  value: -0.020414330466267994
  sigma: .nan
- name: wrist_3.vx
  value: -0.005765111568632522
  sigma: .nan
- name: wrist_3.vy
  value: -0.01716401915950387
  sigma: .nan
- name: wrist_3.vz
  value: 0.8420405895470329
  sigma: .nan
- name: home.wx
  value: 1.5914526237951927
  sigma: .nan
- name: home.wy
  value: -0.007630800030841825
  sigma: .nan
- name: home.wz
  value: 0.015197716381953351
  sigma: .nan
- name: home.vx
  value: -0.8395952411153677
  sigma: .nan
- name: home.vy
  value: -0.13614713366635148
  sigma: .nan
- name: home.vz
  value: 0.1328051150097089
  sigma: .nan
correlation: null
identifiability:
  n_parameters: 42
  rank: 42
  full_rank: true
  condition_number: 109.39171865701623
  rcond: 1.0e-08
  singular_values: [2.5511170360689936, 2.5317597626084942, 2.2946929141270607, 2.0490397848903354, 1.856076305382421, 1.807096844941262,
    1.2685417672706676, 1.184976481664879, 1.0999859399784917, 1.0200906239146157, 0.9808732292691967, 0.9720997824879507,
    0.9239308238229421, 0.917994958038582, 0.8423391419059837, 0.7976017505951766, 0.655556900179672, 0.6181963197429734,
    0.6003084724182421, 0.5675834053673945, 0.5414885410352189, 0.5001512956892576, 0.4141256974401102, 0.3909919802759893,
    0.2801246220003839, 0.2660564680933318, 0.22512701551861025, 0.21276633631231723, 0.15949834374956315, 0.145271924738136,
    0.10363852644545475, 0.09643341329960538, 0.06854191779504368, 0.06105859615943916, 0.054161053423562595, 0.05220590985262147,
    0.03752305298046444, 0.036228532821965795, 0.03377662567217615, 0.03034879512497811, 0.02714001788995209, 0.02332093386399473]
  unidentifiable_directions: []
history:
- iteration: 0
  cost: 3.336410398409235
  position_mean_mm: 3.336410398409235
  orientation_mean_deg: 0.40549814509682064
  update_norm: 0.0
- iteration: 1
  cost: 2.1340154450645867
  position_mean_mm: 2.1340154450645867
  orientation_mean_deg: 0.29697622773758964
  update_norm: 0.08700815313283651
- iteration: 2
  cost: 1.5209753630839133
  position_mean_mm: 1.5209753630839133
  orientation_mean_deg: 0.29377264683174364
  update_norm: 0.0014785827024170267
- iteration: 3
  cost: 1.5212178428819465
  position_mean_mm: 1.5212178428819465
  orientation_mean_deg: 0.2937694657460449
  update_norm: 1.8355412896791505e-05
- iteration: 4
  cost: 1.521217878039067
  position_mean_mm: 1.521217878039067
  orientation_mean_deg: 0.29376946815685717
  update_norm: 3.958496687087223e-09
- iteration: 5
  cost: 1.5212178783719572
  position_mean_mm: 1.5212178783719572
  orientation_mean_deg: 0.29376946818021704
  update_norm: 3.904837932488163e-11
metrics:
  reprojection_rms_px: 0.38806154670153137
  marker_map_rms_px: 0.38827096905526837
  hand_eye_consistency_mean_mm: 3.2954492375254834
  hand_eye_consistency_mean_deg: 0.4054981450968218
  n_images: 12
  n_configurations: 12
  identification_residual_mean_mm: 1.5212178783719572
  validation_reprojection_rms_px: 3.626316016481903
  validation_reprojection_median_image_rms_px: 3.401824425772674
  n_validation_images: 4
  validation_vs_truth:
    n: 4
    position_mean_mm: 3.6640894072500503
    position_rms_mm: 3.950918633849784
    position_max_mm: 4.910850357247776
    orientation_mean_deg: 0.4726040417954861
    orientation_rms_deg: 0.49349083298172625
    orientation_max_deg: 0.611672680136829
    position_mean_abs_xyz_mm: [1.7299677960228994, 1.357382375773361, 2.292467045806183]
  validation_vs_truth_nominal_model:
    n: 4
    position_mean_mm: 3.388844689627817
    position_rms_mm: 3.441320147600997
    position_max_mm: 4.091714678875022
    orientation_mean_deg: 0.3913021688723393
    orientation_rms_deg: 0.4082810544528026
    orientation_max_deg: 0.5763599756876366
    position_mean_abs_xyz_mm: [1.3309633981025555, 1.8643390110767155, 1.8536968866660741]
  validation_vs_truth_cell:
    n: 4
    position_mean_mm: 4.5127969995781525
    position_rms_mm: 4.6970621061938775
    position_max_mm: 5.7729811096736094
    orientation_mean_deg: 0.4737298743722016
    orientation_rms_deg: 0.5146840172401264
    orientation_max_deg: 0.7769274664584385
    position_mean_abs_xyz_mm: [2.7489059352553964, 2.355835298259716, 2.3425618080812085]
    hand_eye_error_position_mm: 5.0315156196660045
    hand_eye_error_rotation_deg: 0.7373905703469358
  marker_map_position_error_rms_mm: 3.433217999059446
  intrinsics: dataset.yaml
  detection: corners.csv
  refine: edge
  features_dropped: {}
  n_images_skipped: 0
skipped: []
timings_s:
  marker_map: 0.2765835479999623
  pnp: 0.024468733000048815
  hand_eye: 0.11656483799993111
  identification: 4.4634065750001355
  total: 4.881166972000074
  wall_total: 5.5049055960000715
options:
  estimate_marker_map: true
  handeye_method: shah
  max_iterations: 20
  min_markers: 1
  init: staged
  refine: edge
  split_seed: null
  dataset: /tmp/fp-old/ds
verdict:
  status: calibrated
  calibrated: true
  reasons: []
  advice: []
  predicted_position_error_mm: null
  predicted_position_error_max_mm: null
  bootstrap: null
