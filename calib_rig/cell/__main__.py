from calib_rig.cell.runner import main

raise SystemExit(main())
