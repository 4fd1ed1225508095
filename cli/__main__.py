from imurig.cli import main

raise SystemExit(main())
