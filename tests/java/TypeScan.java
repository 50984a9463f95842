// TypeScan: asks lcm-spy's own type database (lcm.spy.LCMTypeDatabase) for every rigsync type by fingerprint.
import lcm.spy.LCMTypeDatabase;

public class TypeScan {
    public static void main(String[] args) throws Exception {
        LCMTypeDatabase db = new LCMTypeDatabase();
        int missing = 0;
        for (String name : args) {
            Class<?> c = Class.forName("rigsync." + name);
            long fp = c.getField("LCM_FINGERPRINT").getLong(null);
            Class<?> found = db.getClassByFingerprint(fp);
            System.out.println(name + " " + (found == c ? "found" : "MISSING"));
            if (found != c)
                missing++;
        }
        System.exit(missing == 0 ? 0 : 1);
    }
}
