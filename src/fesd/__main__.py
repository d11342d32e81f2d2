from fesd.cli import main

raise SystemExit(main())
