# The bad-input catalogue: every file here is a different fault. tests/test_bad_input.py runs
# `skyform run FILE --out DIR` on each and requires exit status 2, exactly one line on stderr
# naming the file, the field (null: the file as a whole) and a fragment of the reason, no
# traceback, and nothing written beside DIR.
#
# `generated:` cases are built by the test in a temporary folder (too large to commit, or not
# a file at all).
files:
  yaml-syntax.yaml:             {field: null, reason: "line 4: not valid YAML"}
  empty.yaml:                   {field: null, reason: "file is empty"}
  comments-only.yaml:           {field: null, reason: "file is empty"}
  binary-junk.yaml:             {field: null, reason: "not a text file"}
  latin1.yaml:                  {field: null, reason: "not UTF-8 text"}
  python-tag.yaml:              {field: null, reason: "python/object/apply:os.system"}
  wrong-type.yaml:              {field: "obstacles[0].radius", reason: "valid number, unable to parse string as a number, got 'big'"}
  unknown-key.yaml:             {field: obstacle, reason: "unknown key 'obstacle' (allowed: name, description"}
  unknown-nested-key.yaml:      {field: params.k_atr, reason: "unknown key 'k_atr' (allowed: k_att"}
  misspelt-method.yaml:         {field: method, reason: "must be 'traditional' or 'improved', got 'improvd'"}
  nan.yaml:                     {field: "drones[0].start[0]", reason: "must be a finite number, got nan"}
  infinity.yaml:                {field: params.k_obs, reason: "must be a finite number, got inf"}
  json-nan.json:                {field: "drones[0].start[0]", reason: "must be a finite number, got nan"}
  negative-radius.yaml:         {field: "obstacles[0].radius", reason: "greater than or equal to 0.001, got -2"}
  zero-radius.yaml:             {field: "obstacles[0].radius", reason: "greater than or equal to 0.001, got 0"}
  negative-height.yaml:         {field: "obstacles[0].height", reason: "greater than or equal to 0.001, got -10"}
  zero-height.yaml:             {field: "obstacles[0].height", reason: "greater than or equal to 0.001, got 0"}
  obstacle-below-ground.yaml:   {field: "obstacles[0].z", reason: "obstacles stand on the ground (z = 0)"}
  start-below-ground.yaml:      {field: "drones[0].start", reason: "start z = -1 is below the ground"}
  start-inside-cylinder.yaml:   {field: "drones[1].start", reason: "lies inside obstacles[0] (cylinder)"}
  goal-inside-cone.yaml:        {field: "followers[0].l", reason: "slot at its leader's goal (36.5359, -2, 10) lies inside obstacles[0] (cone)"}
  starts-too-close.yaml:        {field: "drones[1].start", reason: "starts 1.5 m from drones[0]'s start, closer than limits.min_distance = 2 m"}
  start-near-solid.yaml:        {field: "drones[1].start", reason: "start (0, 4, 5) is 0.1 m from the solid of obstacles[0] (cylinder), closer than limits.min_clearance = 0.2 m"}
  goal-near-solid.yaml:         {field: "drones[1].goal", reason: "goal (10, 4, 12.1) is 0.1 m from the solid of obstacles[0] (cylinder), closer than limits.min_clearance = 0.2 m"}
  goals-below-min-distance.yaml: {field: "drones[1].goal", reason: "goals of drones[0] and drones[1] are 4 m apart, closer than limits.min_distance = 5 m"}
  slots-below-min-distance.yaml: {field: "followers[0].l", reason: "formation slots of leader and followers[0] are 3.5 m apart, closer than limits.min_distance = 4 m"}
  same-start.yaml:              {field: "drones[1].start", reason: "starts at the same point as drones[0]"}
  prism-clockwise.yaml:         {field: "obstacles[0].vertices", reason: "vertices must be in counter-clockwise order"}
  prism-not-convex.yaml:        {field: "obstacles[0].vertices", reason: "polygon is not convex: the boundary at vertex 2 is a right turn"}
  prism-two-vertices.yaml:      {field: "obstacles[0].vertices", reason: "a polygon needs at least 3 vertices, got 2"}
  prism-with-radius.yaml:       {field: "obstacles[0]", reason: "a prism has no 'x'; give its vertices"}
  follower-slot-collision.yaml: {field: "followers[1].l", reason: "slots of followers[0] and followers[1] coincide"}
  spacing-below-rho-rep.yaml:   {field: "followers[0].l", reason: "2.5 m apart, closer than params.rho_rep = 3 m"}
  max-iterations-zero.yaml:     {field: stop.max_iterations, reason: "greater than or equal to 1, got 0"}
  re-outside.yaml:              {field: params.re, reason: "must be less than 1, got 1.0"}
  zero-tolerance.yaml:          {field: stop.goal_tolerance, reason: "must be greater than 0, got 0"}
  beta-out-of-range.yaml:       {field: "followers[0].beta_deg", reason: "less than or equal to 90, got 120"}
  toml-syntax.toml:             {field: null, reason: "not valid TOML (Unclosed array (at line 4"}
  toml-wrong-type.toml:         {field: stop.max_iterations, reason: "valid integer, unable to parse string as an integer, got 'lots'"}
  json-syntax.json:             {field: null, reason: "line 1: not valid JSON"}
  top-level-list.yaml:          {field: null, reason: "top level must be a mapping of keys, got list"}
  string-for-list.yaml:         {field: obstacles, reason: "must be a list, got the text 'none'"}
  vector-too-short.yaml:        {field: "drones[0].goal", reason: "must be a list of three numbers [x, y, z] (metres), got a list of 2"}
  huge-number.yaml:             {field: "drones[0].start[0]", reason: "less than or equal to 100000, got 1e+300"}
  huge-integer.yaml:            {field: stop.max_iterations, reason: "less than or equal to 1000000, got 1000000000000000000000000000000"}
  memory-product.yaml:          {field: stop.max_iterations, reason: "1000000 iterations x 200 drones needs 4.5 GiB of trajectory (limit 4 GiB)"}
  wrong-extension.txt:          {field: null, reason: "unknown file type '.txt' (allowed: .yaml, .yml, .toml, .json)"}
  name-traversal.yaml:          {field: name, reason: "(no '/', no spaces), got '../../evil'"}
  duplicate-key.yaml:           {field: null, reason: "line 9: not valid YAML (key 'radius' given twice (first on line 7))"}
  bool-as-number.yaml:          {field: params.k_rep, reason: "must be a number, not true/false, got false"}
  formation-and-drones.yaml:    {field: drones, reason: "not both"}
  no-drones.yaml:               {field: drones, reason: "no drones: give at least one"}
  followers-without-leader.yaml: {field: followers, reason: "followers need a leader"}
  bad-color.yaml:               {field: "drones[0].color", reason: "must be #rrggbb (six hex digits), got 'red'"}
  multiple-documents.yaml:      {field: null, reason: "expected a single document in the stream"}
  tab-indent.yaml:              {field: null, reason: "line 2: not valid YAML"}
  alias-bomb.yaml:              {field: description, reason: "must be a valid string, got a list of 9"}
  deep-nesting.json:            {field: null, reason: "nested too deeply"}
  vertical-below-min-distance.yaml: {field: limits.min_vertical_distance, reason: "1.5 m is below limits.min_distance = 2 m; the vertical distance must be at least min_distance"}
  starts-stacked-under-downwash.yaml: {field: "drones[1].start", reason: "starts 1.5 m from drones[0]'s start, closer than limits.min_distance = 2 m (with limits.min_vertical_distance, measured as an ellipsoid)"}
  control-characters.yaml:      {field: '''evil\nkey\x1b[2J''', reason: 'unknown key ''evil\nkey\x1b[2J'''}
  motion-times-not-increasing.yaml: {field: "obstacles[0].motion.path", reason: "times must increase: point 2 has t = 10 s after t = 10 s"}
  window-ends-before-start.yaml:  {field: "obstacles[0].active", reason: "the window ends (t1 = 20 s) before it starts (t0 = 40 s)"}
  solid-moves-onto-start.yaml:    {field: "obstacles[0].motion", reason: "moves onto drones[1].start = (0, 5, 5): at t = 20 s the start is inside"}
  solid-moves-onto-home.yaml:     {field: "obstacles[0].motion", reason: "moves onto takeoff.homes[1] = (15, 28, 0)"}
  motion-point-malformed.yaml:    {field: "obstacles[0].motion.path[0]", reason: "at most 3 items"}
  motion-unknown-key.yaml:        {field: "obstacles[0].motion.path", reason: "required key is missing"}
generated:
  too-many-drones.yaml:         {field: drones, reason: "20001 drones is more than the limit of 20000"}
  too-many-followers.yaml:      {field: followers, reason: "20000 followers is more than the limit of 19999 (with its leader, 20000 drones)"}
  too-many-obstacles.yaml:      {field: obstacles, reason: "1001 obstacles is more than the limit of 1000"}
  too-large.yaml:               {field: null, reason: "file is larger than 20 MiB"}
  a-folder.yaml:                {field: null, reason: "not a regular file"}
  missing.yaml:                 {field: null, reason: "no such file"}
  "new\nline.yaml":              {field: null, reason: "no such file"}
