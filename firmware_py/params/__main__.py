from firmware_py.params.doc import main

raise SystemExit(main())
